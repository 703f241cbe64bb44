"""Which interpreter runs the worker, the add-on's one warm worker, and the one-line
messages when none can run."""

from __future__ import annotations

import os

from ddfho.errors import DdfhoError
from ddfho.worker.client import WorkerPool
from ddfho.worker.discovery import FIX, find_worker_python

#: The add-on's warm worker: started by the first reconstruction (or at once, with the
#: preference), kept for the next ones, stopped when idle, on unregister and at exit.
POOL = WorkerPool(idle_timeout_s=600.0)


def resolve_python(configured: str) -> str:
    """The configured interpreter (checked to exist) or an automatically found one.

    Raises:
        DdfhoError: when the configured file does not exist or none is found.
    """
    if configured:
        if not os.path.isfile(configured):
            raise DdfhoError(f"the worker Python {configured} does not exist; {FIX}")
        return configured
    found = find_worker_python()
    if not found:
        raise DdfhoError(f"no Python with ddfho and torch was found for the worker; {FIX}")
    return found


def shared_pool(idle_timeout_s: float) -> WorkerPool:
    """The add-on's pool with the preference's idle timeout (a new timeout applies to
    the next worker started)."""
    POOL.idle_timeout_s = float(idle_timeout_s)
    return POOL


def stop_worker(wait: float | None = None) -> None:
    """Stop the warm worker (the add-on is disabled, Blender quits)."""
    POOL.stop(wait)
