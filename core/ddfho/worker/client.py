"""Drive a ``ddfho worker`` process from another program, e.g. Blender (docs/worker.md).

Stdlib and numpy only, no torch, no bpy: this runs inside Blender's own Python.
``poll()`` never blocks, so a UI timer can call it; ``wait()`` blocks, for batch use::

    client = WorkerClient(find_worker_python(), request).start()
    while not client.done:
        for ev in client.poll(): ...     # "started", "progress", then one final event
    client.result or client.error

Every run ends with exactly one final event ("result", "error" or "cancelled"), also
when the worker crashes, hangs or cannot start: the client then makes the error event
itself.  The client adds ``"received"`` (``time.monotonic()`` at arrival) to each event.
"""

from __future__ import annotations

import collections
import queue
import signal
import subprocess
import threading
import time

from ddfho.errors import DdfhoError
from ddfho.worker.discovery import FIX, check_worker_python, find_worker_python, worker_env
from ddfho.worker.protocol import CANCEL, FINAL, parse_event, parse_request, to_line

__all__ = ["WorkerClient", "check_worker_python", "find_worker_python"]


class WorkerClient:
    """One reconstruction in a worker process.

    python: the interpreter (see :func:`find_worker_python`); request: the request
    object (docs/worker.md; numpy arrays and paths are fine); stall_timeout_s: with no
    event for this long the worker is killed and the run ends in an error; env: the
    worker's environment (default ours, without PYTHONHOME); grace_s: after a cancel
    (or a final event) the worker gets this long to exit before it is terminated, and
    as long again before it is killed.
    """

    def __init__(self, python: str, request: dict, stall_timeout_s: float = 120, env: dict | None = None,
                 grace_s: float = 3.0):
        self.python = python
        self.request = request
        self.stall_timeout_s = float(stall_timeout_s)
        self.env = env
        self.grace_s = float(grace_s)
        self.returncode: int | None = None
        self._queue: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._final: dict | None = None
        self._finished = threading.Event()
        self._proc: subprocess.Popen | None = None
        self._started = False
        self._stderr = collections.deque(maxlen=20)
        self._last_event = 0.0
        self._cancelled = False
        self._stop_at: float | None = None  # when to terminate (then kill) the worker

    # -- public API ---------------------------------------------------------------

    def start(self) -> WorkerClient:
        """Start the worker and send the request; returns at once (``self``)."""
        if self._started:
            raise RuntimeError("this WorkerClient was already started; make a new one for another run")
        self._started = True
        try:
            parse_request(self.request)
            line = to_line(self.request).encode("ascii")
        except (DdfhoError, TypeError, ValueError) as exc:
            return self._fail(str(exc))
        try:
            self._proc = subprocess.Popen([self.python, "-m", "ddfho.worker"], stdin=subprocess.PIPE,
                                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=worker_env(self.env),
                                          bufsize=0)
        except OSError as exc:
            return self._fail(f"cannot start the worker Python {self.python} ({exc.strerror or exc}); {FIX}")
        self._last_event = time.monotonic()
        try:
            self._proc.stdin.write(line)
            self._proc.stdin.flush()
        except OSError:
            pass  # it died at once; the watcher reports how
        reader = self._thread(self._read_events, "stdout")
        errors = self._thread(self._read_stderr, "stderr")
        self._thread(lambda: self._supervise(reader, errors), "supervisor")
        return self

    def poll(self) -> list[dict]:
        """The events that arrived since the last call (never blocks)."""
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def cancel(self) -> None:
        """Ask the worker to stop (returns at once); it is terminated after ``grace_s``
        and killed after another ``grace_s``.  The run ends with "cancelled"."""
        if not self._started or self._finished.is_set() or self._proc is None:
            return
        with self._lock:
            self._cancelled = True
            if self._stop_at is None:
                self._stop_at = time.monotonic() + self.grace_s
        try:
            self._proc.stdin.write(to_line(CANCEL).encode("ascii"))
            self._proc.stdin.flush()
            self._proc.stdin.close()
        except (OSError, ValueError):
            pass

    def wait(self, timeout: float | None = None) -> dict | None:
        """Block until the run is over and the process gone; the final event, or None
        on timeout."""
        if not self._started:
            raise RuntimeError("call start() before wait()")
        self._finished.wait(timeout)
        return self._final if self._finished.is_set() else None

    @property
    def done(self) -> bool:
        """The final event has arrived and the worker process is gone."""
        return self._finished.is_set()

    @property
    def final(self) -> dict | None:
        return self._final

    @property
    def result(self) -> dict | None:
        """The "result" event ({"mesh", "vertices", "faces", "seconds"}), if it ended so."""
        return self._final if self._final is not None and self._final["type"] == "result" else None

    @property
    def error(self) -> str | None:
        """The one-line message of the "error" event, if it ended so."""
        return self._final["message"] if self._final is not None and self._final["type"] == "error" else None

    @property
    def stderr_tail(self) -> list[str]:
        """The worker's last stderr lines (and stray stdout lines), for diagnostics."""
        return list(self._stderr)

    def __enter__(self) -> WorkerClient:
        return self if self._started else self.start()

    def __exit__(self, *exc) -> None:
        if not self.done:
            self.cancel()
            self.wait()

    # -- internals ----------------------------------------------------------------

    def _thread(self, target, name: str) -> threading.Thread:
        thread = threading.Thread(target=target, name=f"ddfho-worker-client-{name}", daemon=True)
        thread.start()
        return thread

    def _put(self, ev: dict) -> None:
        with self._lock:
            if self._final is not None:
                return
            if ev["type"] in FINAL:
                self._final = ev
                if self._stop_at is None:
                    self._stop_at = time.monotonic() + self.grace_s
            self._queue.put(ev)

    def _fail(self, message: str) -> WorkerClient:
        self._put({"type": "error", "message": message, "received": time.monotonic()})
        self._finished.set()
        return self

    def _read_events(self) -> None:
        for raw in iter(self._proc.stdout.readline, b""):
            ev = parse_event(raw)
            if ev is None:  # not an event: keep it for diagnostics, never break the stream
                text = raw.decode("utf-8", "replace").rstrip()
                if text:
                    self._stderr.append(text)
                continue
            self._last_event = ev["received"] = time.monotonic()
            self._put(ev)

    def _read_stderr(self) -> None:
        for raw in iter(self._proc.stderr.readline, b""):
            text = raw.decode("utf-8", "replace").rstrip()
            if text:
                self._stderr.append(text)

    def _supervise(self, reader: threading.Thread, errors: threading.Thread) -> None:
        """Enforce the stall timeout and the cancel / exit grace periods, reap the
        process and make the final event if the worker did not send one."""
        proc = self._proc
        terminated = False
        while proc.poll() is None:
            now = time.monotonic()
            if self._stop_at is not None and now > self._stop_at:
                if terminated:
                    proc.kill()
                else:
                    proc.terminate()
                    terminated = True
                    self._stop_at = now + self.grace_s
            elif self._final is None and not self._cancelled and now - self._last_event > self.stall_timeout_s:
                proc.kill()
                self._put({"type": "error", "received": now, "message": (
                    f"the worker stopped responding for {self.stall_timeout_s:g} s and was stopped")})
            reader.join(0.05)
            if not reader.is_alive():
                try:
                    proc.wait(0.05)
                except subprocess.TimeoutExpired:
                    pass
        self.returncode = proc.returncode
        reader.join(1.0)  # a grandchild may keep the pipes open: do not wait for it forever
        errors.join(1.0)
        if self._final is None:
            if self._cancelled:
                self._put({"type": "cancelled", "received": time.monotonic()})
            else:
                self._put({"type": "error", "message": self._crash_message(proc.returncode),
                           "received": time.monotonic()})
        for pipe in (proc.stdin, proc.stdout, proc.stderr):
            try:
                pipe.close()
            except (OSError, ValueError):
                pass
        self._finished.set()

    def _crash_message(self, code: int) -> str:
        if code < 0:
            try:
                how = f"was killed by signal {-code} ({signal.Signals(-code).name})"
            except ValueError:
                how = f"was killed by signal {-code}"
        else:
            how = f"exited with code {code}"
        lines = [ln for ln in self._stderr if ln.strip(" ^~")][-2:]  # not a traceback's caret lines
        tail = f": {' | '.join(lines)}" if lines else " (no output)"
        hint = f"; {FIX}" if any("No module named" in line for line in lines) else ""
        return f"the worker ({self.python}) {how} before a result{tail}{hint}"
