"""``ddfho worker``: one reconstruction in its own process, driven over pipes (docs/worker.md).

Reads the request (first stdin line, or ``--request FILE``), sends events on stdout
and watches stdin for ``{"type": "cancel"}`` or EOF (the parent died), which stops the
run at its next progress point.  Exit codes: 0 result, 1 error, 3 cancelled.

Importing this module is cheap (no torch): the CLI builds its parser from it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import threading
import time
import traceback
from pathlib import Path

from ddfho.errors import DdfhoError
from ddfho.recon.photo import reconstruct_mesh, report_stage
from ddfho.worker.protocol import EXIT_CANCELLED, EXIT_ERROR, EXIT_OK, event, one_line, parse_request, to_line


class Cancelled(Exception):
    """Raised at a progress point once the parent asked to stop."""


class Events:
    """Writes events, one line each, flushed at once.  A closed pipe (the parent is
    gone) is not an error: it cancels the run."""

    def __init__(self, stream, cancel: threading.Event):
        self.stream = stream
        self.cancel = cancel

    def send(self, kind: str, **fields) -> None:
        try:
            self.stream.write(to_line(event(kind, **fields)))
            self.stream.flush()
        except (BrokenPipeError, ValueError, OSError):
            self.cancel.set()


def stdin_lines(fd: int = 0):
    """Lines (bytes) from a file descriptor until EOF.  Raw reads, not ``sys.stdin``:
    the watcher thread may still be blocked in a read when the process exits, and a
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


def watch_stdin(lines, cancel: threading.Event, eof_cancels: bool) -> threading.Thread:
    """A daemon thread that sets ``cancel`` on a cancel line of ``lines`` (or at their
    end if ``eof_cancels``)."""

    def run() -> None:
        for raw in lines:
            with contextlib.suppress(ValueError):
                obj = json.loads(raw)
                if isinstance(obj, dict) and obj.get("type") == "cancel":
                    break
        else:
            if not eof_cancels:
                return
        cancel.set()

    thread = threading.Thread(target=run, name="ddfho-worker-stdin", daemon=True)
    thread.start()
    return thread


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


def write_mesh_npz(path: Path, vertices, faces) -> Path:
    """Write ``vertices`` (V, 3) float32 and ``faces`` (F, 3) int32 to an .npz, atomically."""
    import numpy as np

    from ddfho.io_utils import atomic_path

    with atomic_path(path) as tmp:
        np.savez(tmp, vertices=np.asarray(vertices, dtype=np.float32), faces=np.asarray(faces, dtype=np.int32))
    return path


def serve(request_text, events: Events, cancel: threading.Event) -> int:
    """Run one request (its JSON text or object), sending progress and the final event;
    returns the exit code."""
    t0 = time.monotonic()

    def report(fraction: float, stage: str) -> None:
        if cancel.is_set():
            raise Cancelled
        events.send("progress", fraction=round(float(fraction), 4), stage=stage)

    try:
        request = parse_request(request_text)
        report_stage(report, "reading inputs")
        if not request.image.is_file():
            raise DdfhoError(f"image not found: {request.image}")
        from ddfho.data.transforms import load_rgb

        image = load_rgb(request.image)
        request.check_image(image.shape[1], image.shape[0])
        verts, faces = reconstruct_mesh(image, request.K, request.hand, request.checkpoint, quality=request.quality,
                                        device=request.device, frame="camera", report=report)
        report_stage(report, "writing mesh")
        extra = {}
        if request.export is not None:
            from ddfho.io_utils import write_mesh

            extra["export"] = str(write_mesh(request.export, verts, faces).resolve())
        path = write_mesh_npz(request.output, verts, faces)
        events.send("result", mesh=str(path.resolve()), vertices=len(verts), faces=len(faces),
                    seconds=round(time.monotonic() - t0, 3), **extra)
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
    cancel = threading.Event()
    with event_stream() as stream:
        events = Events(stream, cancel)
        events.send("started", pid=os.getpid())
        stdin = stdin_lines(0)
        if args.request:
            try:
                request = Path(args.request).read_text()
            except (OSError, UnicodeDecodeError) as exc:
                events.send("error", message=one_line(f"cannot read the request file {args.request} ({exc})"))
                return EXIT_ERROR
            # stdin may be /dev/null here: only a cancel line stops the run.
            watch_stdin(stdin, cancel, eof_cancels=False)
        else:
            request = next(stdin, b"")
            if not request.strip():
                events.send("error", message="no request: send one JSON request line on stdin or pass --request FILE")
                return EXIT_ERROR
            watch_stdin(stdin, cancel, eof_cancels=True)
        return serve(request, events, cancel)


DESCRIPTION = ("Reconstruct one object in this process: a JSON request on stdin (or --request FILE), "
               "JSON events on stdout, {\"type\": \"cancel\"} or EOF on stdin stops it (docs/worker.md).")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--request", metavar="FILE", help="read the request from FILE instead of the first stdin line")
    mode.add_argument("--check", action="store_true",
                      help="print versions; exit 0 if torch and the model code import (interpreter check)")
    mode.add_argument("--register", action="store_true",
                      help="record this interpreter as the worker Python for the Blender add-on")


def build_parser(prog: str = "ddfho worker") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    add_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    return run(build_parser("python -m ddfho.worker").parse_args(argv))
