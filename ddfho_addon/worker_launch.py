"""Which interpreter runs the worker, and the one-line messages when none can."""

from __future__ import annotations

import os

from ddfho.errors import DdfhoError
from ddfho.worker.discovery import FIX, find_worker_python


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
