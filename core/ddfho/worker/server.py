"""``ddfho worker``: a process that serves reconstructions over pipes (docs/worker.md).

It sends ``ready`` and then serves JSON requests from stdin, one per line, one at a
time, until stdin ends or it has been idle for ``--idle-timeout`` seconds.  The loaded
model is kept between requests while their checkpoint (path and file) and device stay
the same.  ``{"type": "cancel"}`` on stdin, or EOF (the parent died), stops the
running request at its next progress point.  ``--request FILE`` serves one request
from a file.  Exit code: that of the last request (0 result, 1 error, 3 cancelled).

Importing this module is cheap (no torch): the CLI builds its parser from it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import queue
import sys
import threading
import time
import traceback
from pathlib import Path

from ddfho import __version__
from ddfho.errors import DdfhoError
from ddfho.recon.photo import reconstruct_mesh, report_stage
from ddfho.worker.protocol import (EXIT_CANCELLED, EXIT_ERROR, EXIT_OK, PROTOCOL_VERSION, event, one_line,
                                   parse_request, request_id, to_line)


class Cancelled(Exception):
    """Raised at a progress point once the parent asked to stop."""


class Events:
    """Writes events, one line each, flushed at once, tagged with ``tag`` (the running
    request's id).  A closed pipe (the parent is gone) is not an error: it sets
    ``broken`` and cancels the running request."""

    def __init__(self, stream, cancel: threading.Event | None = None):
        self.stream = stream
        self.cancel = cancel or threading.Event()
        self.tag: dict = {}
        self.broken = False

    def send(self, kind: str, **fields) -> None:
        try:
            self.stream.write(to_line(event(kind, **self.tag, **fields)))
            self.stream.flush()
        except (BrokenPipeError, ValueError, OSError):
            self.broken = True
            self.cancel.set()


def stdin_lines(fd: int = 0):
    """Lines (bytes) from a file descriptor until EOF.  Raw reads, not ``sys.stdin``:
    the reader thread may still be blocked in a read when the process exits, and a
    daemon thread holding the buffered reader's lock can abort interpreter shutdown."""
    pending = b""
    while True:
        try:
            chunk = os.read(fd, 65536)
        except OSError:
            chunk = b""
        if not chunk:
            if pending:
                yield pending
            return
        pending += chunk
        *lines, pending = pending.split(b"\n")
        yield from lines


class Inbox:
    """Reads stdin in a daemon thread: cancel lines cancel the running request (when
    their id is theirs or absent), other non-empty lines queue up as requests, EOF
    cancels the running request (if ``eof_cancels``) and ends :meth:`next_request`."""

    _EOF = object()

    def __init__(self, lines, eof_cancels: bool = True):
        self._queue: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._current: tuple[object, threading.Event] | None = None
        self.eof_cancels = eof_cancels
        self.closed = False
        threading.Thread(target=self._read, args=(lines,), name="ddfho-worker-stdin", daemon=True).start()

    def _read(self, lines) -> None:
        for raw in lines:
            if not raw.strip():
                continue
            obj = None
            with contextlib.suppress(ValueError):
                obj = json.loads(raw)
            if isinstance(obj, dict) and obj.get("type") == "cancel":
                with self._lock:
                    if self._current is not None and obj.get("id") in (None, self._current[0]):
                        self._current[1].set()
                continue
            self._queue.put(raw)
        with self._lock:
            self.closed = True
            if self.eof_cancels and self._current is not None:
                self._current[1].set()
        self._queue.put(self._EOF)

    def next_request(self, timeout: float | None = None):
        """The next request line (bytes), or None at EOF or after ``timeout`` s idle."""
        try:
            item = self._queue.get(timeout=timeout)
        except queue.Empty:
            return None
        return None if item is self._EOF else item

    def begin(self, rid) -> threading.Event:
        """The cancel flag of the request ``rid`` that starts now (set at once if stdin
        already ended and EOF cancels)."""
        cancel = threading.Event()
        with self._lock:
            self._current = (rid, cancel)
            if self.closed and self.eof_cancels:
                cancel.set()
        return cancel

    def end(self) -> None:
        with self._lock:
            self._current = None


@contextlib.contextmanager
def event_stream():
    """A text stream on the real stdout for events; meanwhile fd 1 and ``sys.stdout``
    point at stderr, so prints from us, libraries or C code never enter the event stream."""
    sys.stdout.flush()
    fd = os.dup(1)
    os.dup2(2, 1)
    saved = sys.stdout
    sys.stdout = sys.stderr
    stream = os.fdopen(fd, "w", encoding="ascii", buffering=1)
    try:
        yield stream
    finally:
        sys.stdout = saved
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
        os.dup2(fd, 1)
        with contextlib.suppress(OSError):
            stream.close()


class ModelCache:
    """The last loaded model, kept while the checkpoint file (path, size, modification
    time) and the device stay the same; ``loaded`` says whether the last
    :meth:`load` read the file, ``seconds`` how long that took."""

    def __init__(self):
        self._key = None
        self._value = None
        self.loaded = False
        self.seconds = 0.0

    def load(self, path, device: str):
        from ddfho.checkpoint import load_model

        path = Path(path)
        try:
            st = path.stat()
            key = (str(path.resolve()), st.st_size, st.st_mtime_ns, str(device))
        except OSError:
            key = None  # let load_model give its one-line error
        if key is not None and key == self._key:
            self.loaded = False
            return self._value
        self._key = self._value = None  # free the old model before the new one loads
        t0 = time.monotonic()
        value = load_model(path, map_location=device)
        self.loaded, self.seconds = True, time.monotonic() - t0
        self._key, self._value = key, value
        return value


def preload() -> None:
    """Import torch and the reconstruction code while no request is waiting (a thread
    started with the worker), so that a worker started ahead of time (the add-on's
    "Start Worker at Once") serves its first request without the imports."""
    with contextlib.suppress(Exception):  # a broken install is reported by the request itself
        import ddfho.checkpoint  # noqa: F401
        import ddfho.model.factory  # noqa: F401
        import ddfho.recon.inputs  # noqa: F401
        import ddfho.recon.reconstruct  # noqa: F401
        from ddfho.data import items  # noqa: F401 - builds the model's inputs


def write_mesh_npz(path: Path, vertices, faces, colours=None) -> Path:
    """Write ``vertices`` (V, 3) float32, ``faces`` (F, 3) int32 and, when given,
    ``colours`` (V, 4) uint8 RGBA to an .npz, atomically."""
    import numpy as np

    from ddfho.io_utils import atomic_path

    arrays = {"vertices": np.asarray(vertices, dtype=np.float32), "faces": np.asarray(faces, dtype=np.int32)}
    if colours is not None:
        arrays["colours"] = np.asarray(colours, dtype=np.uint8)
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)
    return path


def serve(request_text, events: Events, cancel: threading.Event, models: ModelCache | None = None) -> int:
    """Run one request (its JSON text or object), sending ``started``, progress and the
    final event; returns the exit code.  ``models`` keeps the model for the next request."""
    t0 = time.monotonic()
    models = models if models is not None else ModelCache()
    events.tag = {"id": request_id(request_text)}
    events.cancel = cancel

    def report(fraction: float, stage: str) -> None:
        if cancel.is_set():
            raise Cancelled
        events.send("progress", fraction=round(float(fraction), 4), stage=stage)

    try:
        events.send("started", pid=os.getpid())
        request = parse_request(request_text)
        report_stage(report, "reading inputs")
        if not request.image.is_file():
            raise DdfhoError(f"image not found: {request.image}")
        from ddfho.data.transforms import load_rgb

        image = load_rgb(request.image)
        request.check_image(image.shape[1], image.shape[0])
        models.loaded = False
        mesh = reconstruct_mesh(image, request.K, request.hand, request.checkpoint, quality=request.quality,
                                device=request.device, frame="camera", report=report, load_model=models.load,
                                colour=request.colour)
        verts, faces = mesh[:2]
        colours = mesh[2] if request.colour else None
        report_stage(report, "writing mesh")
        extra = {}
        if request.export is not None:
            from ddfho.io_utils import write_mesh

            extra["export"] = str(write_mesh(request.export, verts, faces, colours=colours).resolve())
        path = write_mesh_npz(request.output, verts, faces, colours)
        events.send("result", mesh=str(path.resolve()), vertices=len(verts), faces=len(faces),
                    seconds=round(time.monotonic() - t0, 3), model_loaded=models.loaded,
                    model_seconds=round(models.seconds if models.loaded else 0.0, 3), **extra)
        return EXIT_OK
    except (Cancelled, KeyboardInterrupt):
        events.send("cancelled")
        return EXIT_CANCELLED
    except DdfhoError as exc:
        events.send("error", message=one_line(exc))
        return EXIT_ERROR
    except Exception as exc:  # noqa: BLE001 - the parent gets every failure as an event
        traceback.print_exc(file=sys.stderr)
        events.send("error", message=one_line(f"{type(exc).__name__}: {exc}"))
        return EXIT_ERROR
    finally:
        events.tag = {}


def check() -> int:
    """Import what a reconstruction needs and print the versions; 0 if all import."""
    import platform

    from ddfho import __version__

    try:
        import numpy
        import torch

        import ddfho.model.factory  # noqa: F401 - the model code must import
        import ddfho.recon.photo  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - reported as one line, as check_worker_python expects
        print(f"{type(exc).__name__}: {one_line(exc)}", file=sys.stderr)
        return EXIT_ERROR
    print(f"ddfho {__version__} | python {platform.python_version()} ({sys.executable}) | torch {torch.__version__} "
          f"(cuda {'yes' if torch.cuda.is_available() else 'no'}) | numpy {numpy.__version__}")
    return EXIT_OK


def register() -> int:
    """Record this interpreter as the worker Python (after checking it works)."""
    from ddfho.worker.discovery import register_python

    code = check()
    if code != EXIT_OK:
        return code
    path = register_python(sys.executable)
    print(f"registered {sys.executable} as the ddfho worker Python in {path}")
    return EXIT_OK


def run(args: argparse.Namespace) -> int:
    """The ``ddfho worker`` command."""
    if args.check:
        return check()
    if args.register:
        return register()
    code = _work(args)
    # Everything is written and flushed; tearing down the interpreter (torch, its
    # thread pools, thousands of objects) would keep the parent waiting for seconds.
    sys.stderr.flush()
    os._exit(code)


def _work(args: argparse.Namespace) -> int:
    with event_stream() as stream:
        events = Events(stream)
        events.send("ready", pid=os.getpid(), protocol=PROTOCOL_VERSION, ddfho=__version__)
        threading.Thread(target=preload, name="ddfho-worker-preload", daemon=True).start()
        models = ModelCache()
        if args.request:
            try:
                request = Path(args.request).read_text()
            except (OSError, UnicodeDecodeError) as exc:
                events.send("error", message=one_line(f"cannot read the request file {args.request} ({exc})"))
                return EXIT_ERROR
            # stdin may be /dev/null here: only a cancel line stops the run.
            inbox = Inbox(stdin_lines(0), eof_cancels=False)
            return serve(request, events, inbox.begin(request_id(request)), models)
        inbox = Inbox(stdin_lines(0))
        code = EXIT_OK
        while not events.broken:
            request = inbox.next_request(timeout=args.idle_timeout or None)
            if request is None:  # EOF, or idle for too long
                break
            code = serve(request, events, inbox.begin(request_id(request)), models)
            inbox.end()
        return code


DESCRIPTION = ("Serve reconstructions in this process: JSON requests on stdin, one per line (or one in "
               "--request FILE), JSON events on stdout; {\"type\": \"cancel\"} on stdin stops the running one, "
               "EOF stops the worker (docs/worker.md).")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--request", metavar="FILE", help="serve the one request in FILE, then exit")
    mode.add_argument("--check", action="store_true",
                      help="print versions; exit 0 if torch and the model code import (interpreter check)")
    mode.add_argument("--register", action="store_true",
                      help="record this interpreter as the worker Python for the Blender add-on")
    parser.add_argument("--idle-timeout", type=float, default=0.0, metavar="S",
                        help="exit after S seconds without a request (default 0: wait until stdin ends)")


def build_parser(prog: str = "ddfho worker") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    add_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    return run(build_parser("python -m ddfho.worker").parse_args(argv))
