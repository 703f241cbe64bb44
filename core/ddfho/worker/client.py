"""Drive ``ddfho worker`` processes from another program, e.g. Blender (docs/worker.md).

Stdlib and numpy only, no torch, no bpy: this runs inside Blender's own Python.
``poll()`` never blocks, so a UI timer can call it; ``wait()`` blocks, for batch use::

    pool = WorkerPool(idle_timeout_s=600)          # keeps one warm worker
    client = WorkerClient(find_worker_python(), request, pool=pool).start()
    while not client.done:
        for ev in client.poll(): ...     # "started", "progress", then one final event
    client.result or client.error
    pool.stop()                                     # e.g. when the add-on is disabled

Without a pool a client starts its own worker and stops it after the run.  Every run
ends with exactly one final event ("result", "error" or "cancelled"), also when the
worker crashes, hangs, speaks another protocol or cannot start: the client then makes
the error event itself, and the pool starts a fresh worker for the next run.  The
client adds ``"received"`` (``time.monotonic()`` at arrival) to each event.
"""

from __future__ import annotations

import atexit
import collections
import itertools
import queue
import signal
import subprocess
import threading
import time

from ddfho import __version__
from ddfho.errors import DdfhoError
from ddfho.worker.discovery import FIX, check_worker_python, find_worker_python, worker_env
from ddfho.worker.protocol import FINAL, PROTOCOL_VERSION, cancel_message, parse_event, parse_request, to_line

__all__ = ["WorkerClient", "WorkerPool", "WorkerProcess", "check_worker_python", "find_worker_python"]

_ids = itertools.count(1)


class WorkerProcess:
    """One ``python -m ddfho.worker`` process that serves runs one at a time.

    python: the interpreter; env: its environment (default ours, without PYTHONHOME);
    idle_timeout_s: the worker exits by itself after this long without a request
    (0: never); grace_s: :meth:`stop` closes stdin, terminates after this long and
    kills after as long again.  Threads read its stdout and stderr and supervise it:
    they route each event to the running :class:`WorkerClient`, enforce its stall
    timeout and its cancel grace period, and end it when the process dies.
    """

    def __init__(self, python: str, env: dict | None = None, idle_timeout_s: float = 0.0, grace_s: float = 3.0):
        self.python = python
        self.env = env
        self.idle_timeout_s = float(idle_timeout_s)
        self.grace_s = float(grace_s)
        self.pid: int | None = None
        self.returncode: int | None = None
        self.ready: dict | None = None  # the worker's "ready" event
        self.requests_served = 0
        self.last_used = time.monotonic()  # when it started or last ended a run
        self._proc: subprocess.Popen | None = None
        self._lock = threading.RLock()
        self._run: WorkerClient | None = None
        self._stderr = collections.deque(maxlen=20)
        self._exited = threading.Event()
        self._stop_at: float | None = None  # when to terminate (then kill) the process
        self._terminated = False
        self._fatal: str | None = None  # why this worker may serve no run (e.g. a protocol mismatch)

    # -- lifetime -------------------------------------------------------------------

    def start(self) -> WorkerProcess:
        """Start the process (returns at once); raises OSError when it cannot start."""
        cmd = [self.python, "-m", "ddfho.worker"]
        if self.idle_timeout_s > 0:
            cmd += ["--idle-timeout", f"{self.idle_timeout_s:g}"]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      env=worker_env(self.env), bufsize=0)
        self.pid = self._proc.pid
        reader = self._thread(self._read_events, "stdout")
        errors = self._thread(self._read_stderr, "stderr")
        self._thread(lambda: self._supervise(reader, errors), "supervisor")
        return self

    @property
    def alive(self) -> bool:
        """Running and usable (not stopping, no protocol mismatch)."""
        return (self._proc is not None and not self._exited.is_set() and self._stop_at is None
                and self._fatal is None)

    @property
    def busy(self) -> bool:
        return self._run is not None

    def stop(self, wait: float | None = None) -> None:
        """End the process: close stdin (the worker cancels a running request and exits),
        terminate after ``grace_s``, kill after another; wait up to ``wait`` s for it."""
        with self._lock:
            if self._proc is None:
                return
            if self._stop_at is None:
                self._stop_at = time.monotonic() + self.grace_s
        self._close_stdin()
        if wait:
            self._exited.wait(wait)

    def wait_exit(self, timeout: float | None = None) -> bool:
        """Block until the process is gone (and reaped); True if it is."""
        return self._exited.wait(timeout)

    @property
    def stderr_tail(self) -> list[str]:
        return list(self._stderr)

    # -- runs -------------------------------------------------------------------------

    def submit(self, run: WorkerClient) -> None:
        """Make ``run`` the running request and send it (once the worker is ready)."""
        with self._lock:
            if self._run is not None:
                raise RuntimeError("this worker is serving another run")
            self._run = run
            run._last_event = time.monotonic()
            if self._fatal is not None:
                run._put({"type": "error", "message": self._fatal, "received": time.monotonic()})
                self._run = None
            elif self._exited.is_set():
                run._put({"type": "error", "message": self._crash_message(), "received": time.monotonic()})
                self._run = None
            elif self.ready is not None:
                self._send_request(run)

    def cancel(self, run: WorkerClient) -> None:
        """Ask the worker to stop ``run``; after ``grace_s`` without its final event the
        process is terminated (then killed) and the run ends as cancelled."""
        with self._lock:
            if self._run is not run:
                return
            run._stop_at = time.monotonic() + self.grace_s
            if self.ready is None:  # nothing sent yet: nothing to cancel in the worker
                run._put({"type": "cancelled", "received": time.monotonic()})
                self._run = None
                return
        self._write(to_line(cancel_message(run.request_id)))

    def _send_request(self, run: WorkerClient) -> None:
        if not self._write(run._line):
            return  # it died; the supervisor reports how
        run._sent = True

    def _write(self, line: str) -> bool:
        try:
            self._proc.stdin.write(line.encode("ascii"))
            self._proc.stdin.flush()
            return True
        except (OSError, ValueError):
            return False

    def _close_stdin(self) -> None:
        try:
            self._proc.stdin.close()
        except (OSError, ValueError):
            pass

    def _finish_run(self, run: WorkerClient, ev: dict) -> None:
        run._put(ev)
        with self._lock:
            if self._run is run:
                self._run = None
                self.requests_served += 1
                self.last_used = time.monotonic()

    # -- threads ------------------------------------------------------------------------

    def _thread(self, target, name: str) -> threading.Thread:
        thread = threading.Thread(target=target, name=f"ddfho-worker-client-{name}", daemon=True)
        thread.start()
        return thread

    def _on_ready(self, ev: dict) -> None:
        # Protocol 1 workers sent "started" first and had no "ready".
        version = ev.get("protocol") if ev["type"] == "ready" else 1
        with self._lock:
            if version != PROTOCOL_VERSION:
                self._fatal = (f"the worker Python {self.python} speaks worker protocol {version} (ddfho "
                               f"{ev.get('ddfho', 'older than 0.1')}), this client protocol {PROTOCOL_VERSION} (ddfho "
                               f"{__version__}); install this ddfho version in the worker's environment "
                               f"(pip install -e . in the checkout, or make setup), or {FIX}")
                run, self._run = self._run, None
                if run is not None:
                    run._put({"type": "error", "message": self._fatal, "received": time.monotonic()})
                self.stop()
                return
            self.ready = ev
            if self._run is not None and not self._run._sent:
                self._send_request(self._run)

    def _read_events(self) -> None:
        for raw in iter(self._proc.stdout.readline, b""):
            ev = parse_event(raw)
            if ev is None:  # not an event: keep it for diagnostics, never break the stream
                text = raw.decode("utf-8", "replace").rstrip()
                if text:
                    self._stderr.append(text)
                continue
            ev["received"] = time.monotonic()
            if self.ready is None and self._fatal is None:  # the first event must be "ready"
                self._on_ready(ev)
                continue
            run = self._run
            if run is None or ev.get("id") != run.request_id:
                continue  # a late event of a run that already ended
            run._last_event = ev["received"]
            if ev["type"] in FINAL:
                self._finish_run(run, ev)
            else:
                run._put(ev)

    def _read_stderr(self) -> None:
        for raw in iter(self._proc.stderr.readline, b""):
            text = raw.decode("utf-8", "replace").rstrip()
            if text:
                self._stderr.append(text)

    def _supervise(self, reader: threading.Thread, errors: threading.Thread) -> None:
        """Enforce the runs' stall timeouts and cancel grace periods and the stop grace
        period, reap the process and end a run it leaves without a final event."""
        proc = self._proc
        while proc.poll() is None:
            now = time.monotonic()
            run = self._run
            stop_at = self._stop_at
            if run is not None and run._stop_at is not None:
                stop_at = run._stop_at if stop_at is None else min(stop_at, run._stop_at)
            if stop_at is not None and now > stop_at:
                if self._terminated:
                    proc.kill()
                else:
                    proc.terminate()
                    self._terminated = True
                with self._lock:
                    self._stop_at = now + self.grace_s
                    if run is not None:
                        run._stop_at = None
            elif (run is not None and run._final is None and run._stop_at is None
                  and now - run._last_event > run.stall_timeout_s):
                proc.kill()
                self._terminated = True
                self._stop_at = now + self.grace_s  # not alive any more: the next run gets a fresh worker
                self._finish_run(run, {"type": "error", "received": now, "message": (
                    f"the worker stopped responding for {run.stall_timeout_s:g} s and was stopped")})
            reader.join(0.05)
            if not reader.is_alive():
                try:
                    proc.wait(0.05)
                except subprocess.TimeoutExpired:
                    pass
        self.returncode = proc.returncode
        reader.join(1.0)  # a grandchild may keep the pipes open: do not wait for it forever
        errors.join(1.0)
        for pipe in (proc.stdin, proc.stdout, proc.stderr):
            try:
                pipe.close()
            except (OSError, ValueError):
                pass
        with self._lock:
            run, self._run = self._run, None
            self._exited.set()
        if run is not None:
            if run._cancelled:
                run._put({"type": "cancelled", "received": time.monotonic()})
            else:
                run._put({"type": "error", "message": self._fatal or self._crash_message(),
                          "received": time.monotonic()})

    def _crash_message(self) -> str:
        code = self.returncode if self.returncode is not None else 0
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


class WorkerPool:
    """Keeps one warm worker and hands it to the runs that come (one at a time).

    A run gets the live idle worker of the same interpreter and environment, or a fresh
    one (the old one is stopped): after a crash, a hang, a cancel that had to kill it,
    an idle timeout, or another interpreter.  :meth:`stop` ends it; a pool stops its
    worker at interpreter exit too.
    """

    def __init__(self, idle_timeout_s: float = 600.0, grace_s: float = 3.0):
        self.idle_timeout_s = float(idle_timeout_s)
        self.grace_s = float(grace_s)
        self.worker: WorkerProcess | None = None
        self._lock = threading.Lock()
        atexit.register(self.stop)

    def acquire(self, python: str, env: dict | None = None) -> WorkerProcess:
        """The worker for the next run (started here if need be); raises OSError when
        the interpreter cannot be started."""
        with self._lock:
            w = self.worker
            # Not one about to time out by itself: a request sent as it exits would be lost.
            fresh = self.idle_timeout_s <= 0 or time.monotonic() - w.last_used < self.idle_timeout_s - 2 \
                if w is not None else False
            if w is not None and w.alive and not w.busy and fresh and w.python == python and w.env == env:
                return w
            if w is not None:
                w.stop()
            self.worker = None
            self.worker = WorkerProcess(python, env, self.idle_timeout_s, self.grace_s).start()
            return self.worker

    def warm_up(self, python: str, env: dict | None = None) -> WorkerProcess:
        """Start the worker now (e.g. when the add-on is enabled), so the first run
        does not wait for its interpreter to start."""
        return self.acquire(python, env)

    def stop(self, wait: float | None = None) -> None:
        """Stop the pool's worker (if any); wait up to ``wait`` s for it to be gone."""
        with self._lock:
            w, self.worker = self.worker, None
        if w is not None:
            w.stop(wait)


class WorkerClient:
    """One reconstruction in a worker process.

    python: the interpreter (see :func:`find_worker_python`); request: the request
    object (docs/worker.md; numpy arrays and paths are fine); stall_timeout_s: with no
    event for this long the worker is killed and the run ends in an error; env: the
    worker's environment (default ours, without PYTHONHOME); grace_s: after a cancel
    the worker gets this long to stop the run before it is terminated, and as long
    again before it is killed; pool: run on the pool's warm worker (default: a worker
    of its own, stopped after the run).
    """

    def __init__(self, python: str, request: dict, stall_timeout_s: float = 120, env: dict | None = None,
                 grace_s: float = 3.0, pool: WorkerPool | None = None):
        self.python = python
        self.request = dict(request)
        self.request_id = self.request.setdefault("id", next(_ids))
        self.stall_timeout_s = float(stall_timeout_s)
        self.env = env
        self.grace_s = float(grace_s)
        self.pool = pool
        self.worker: WorkerProcess | None = None
        self._queue: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._final: dict | None = None
        self._finished = threading.Event()
        self._started = False
        self._sent = False
        self._line = ""
        self._last_event = 0.0
        self._cancelled = False
        self._stop_at: float | None = None

    # -- public API ---------------------------------------------------------------

    def start(self) -> WorkerClient:
        """Send the request to a worker (started if need be); returns at once (``self``)."""
        if self._started:
            raise RuntimeError("this WorkerClient was already started; make a new one for another run")
        self._started = True
        try:
            parse_request(self.request)
            self._line = to_line(self.request)
            self._line.encode("ascii")
        except (DdfhoError, TypeError, ValueError) as exc:
            return self._fail(str(exc))
        try:
            if self.pool is not None:
                self.worker = self.pool.acquire(self.python, self.env)
            else:
                self.worker = WorkerProcess(self.python, self.env, grace_s=self.grace_s).start()
        except OSError as exc:
            return self._fail(f"cannot start the worker Python {self.python} ({exc.strerror or exc}); {FIX}")
        self.worker.submit(self)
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
        """Ask the worker to stop the run (returns at once).  A worker that does not
        stop it within ``grace_s`` is terminated, and killed after another ``grace_s``;
        the run ends with "cancelled" either way."""
        if not self._started or self._final is not None or self.worker is None:
            return
        self._cancelled = True
        self.worker.cancel(self)

    def wait(self, timeout: float | None = None) -> dict | None:
        """Block until the run is over (and, without a pool, its worker gone); the
        final event, or None on timeout."""
        if not self._started:
            raise RuntimeError("call start() before wait()")
        self._finished.wait(timeout)
        return self._final if self._finished.is_set() else None

    @property
    def done(self) -> bool:
        """The final event has arrived (and, without a pool, the worker is gone)."""
        return self._finished.is_set()

    @property
    def final(self) -> dict | None:
        return self._final

    @property
    def returncode(self) -> int | None:
        """The worker's exit code, once it has exited (None while it lives on in a pool)."""
        return self.worker.returncode if self.worker is not None else None

    @property
    def pid(self) -> int | None:
        """The worker process's id (None if none was started)."""
        return self.worker.pid if self.worker is not None else None

    @property
    def result(self) -> dict | None:
        """The "result" event ({"mesh", "vertices", "faces", "seconds", "model_loaded", ...})."""
        return self._final if self._final is not None and self._final["type"] == "result" else None

    @property
    def error(self) -> str | None:
        """The one-line message of the "error" event, if it ended so."""
        return self._final["message"] if self._final is not None and self._final["type"] == "error" else None

    @property
    def stderr_tail(self) -> list[str]:
        """The worker's last stderr lines (and stray stdout lines), for diagnostics."""
        return self.worker.stderr_tail if self.worker is not None else []

    def __enter__(self) -> WorkerClient:
        return self if self._started else self.start()

    def __exit__(self, *exc) -> None:
        if not self.done:
            self.cancel()
            self.wait()

    # -- internals (called by WorkerProcess) --------------------------------------------

    def _put(self, ev: dict) -> None:
        with self._lock:
            if self._final is not None:
                return
            if ev["type"] in FINAL:
                self._final = ev
            self._queue.put(ev)
        if ev["type"] in FINAL:
            if self.pool is None and self.worker is not None:  # a worker of its own: end it first
                threading.Thread(target=self._end_own_worker, daemon=True).start()
            else:
                self._finished.set()

    def _end_own_worker(self) -> None:
        self.worker.stop()
        self.worker.wait_exit()
        self._finished.set()

    def _fail(self, message: str) -> WorkerClient:
        self._put({"type": "error", "message": message, "received": time.monotonic()})
        self._finished.set()
        return self
