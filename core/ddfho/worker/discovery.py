"""Which Python runs the worker: discovery, registration and a check (stdlib only).

Blender's own Python has no torch, so the add-on runs ``ddfho worker`` with another
interpreter, found in this order by :func:`find_worker_python`:

1. the environment variable ``DDFHO_WORKER_PYTHON``;
2. the current interpreter, if ddfho and torch are importable there;
3. the one recorded by ``ddfho worker --register`` in
   ``$XDG_CONFIG_HOME/ddfho/worker.json`` (default ``~/.config``);
4. the interpreter of a ``ddfho`` script on ``PATH``.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ENV_VAR = "DDFHO_WORKER_PYTHON"
FIX = "point the add-on's Worker Python preference at the .venv/bin/python that `make setup` built"


def worker_env(env: dict | None = None) -> dict:
    """The environment for a worker process: ``env``, or ours without PYTHONHOME (which
    names the parent's Python, e.g. Blender's, and breaks any other interpreter)."""
    if env is not None:
        return dict(env)
    out = dict(os.environ)
    out.pop("PYTHONHOME", None)
    return out


def registry_path() -> Path:
    """``$XDG_CONFIG_HOME/ddfho/worker.json`` (``~/.config`` when unset or relative)."""
    base = os.environ.get("XDG_CONFIG_HOME", "")
    root = Path(base) if base and os.path.isabs(base) else Path.home() / ".config"
    return root / "ddfho" / "worker.json"


def register_python(python: str) -> Path:
    """Record ``python`` as the worker interpreter (atomically); returns the file."""
    from ddfho.io_utils import atomic_path

    path = registry_path()
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps({"python": str(python)}, indent=2) + "\n")
    return path


def registered_python() -> str | None:
    """The registered interpreter, if the record is readable and the file exists."""
    try:
        python = json.loads(registry_path().read_text()).get("python")
    except (OSError, ValueError, AttributeError):
        return None
    return python if isinstance(python, str) and os.path.isfile(python) else None


def _importable(*names: str) -> bool:
    for name in names:
        try:
            if importlib.util.find_spec(name) is None:
                return False
        except (ImportError, ValueError):  # ValueError: sys.modules[name] is None (blocked)
            return False
    return True


def _script_python(script: str) -> str | None:
    """The interpreter named in a console script's ``#!`` line."""
    try:
        with open(script, "rb") as fh:
            first = fh.readline(4096).decode("utf-8", "replace").strip()
    except OSError:
        return None
    if not first.startswith("#!"):
        return None
    words = first[2:].split()
    if not words:
        return None
    if os.path.basename(words[0]) == "env" and len(words) > 1:
        return shutil.which(words[-1])
    return words[0] if os.path.isfile(words[0]) else None


def find_worker_python() -> str | None:
    """The interpreter to run the worker with (order in the module docstring), or None."""
    if os.environ.get(ENV_VAR):
        return os.environ[ENV_VAR]
    if sys.executable and _importable("ddfho", "torch"):
        return sys.executable
    registered = registered_python()
    if registered:
        return registered
    script = shutil.which("ddfho")
    return _script_python(script) if script else None


_checked: set[tuple[str, int]] = set()  # (absolute path, mtime) of interpreters that passed


def check_worker_python(python: str | None, timeout: float = 60) -> str | None:
    """None if ``python -m ddfho.worker --check`` succeeds, else a one-line message
    naming the interpreter, what failed and the fix.  Successes are cached per
    interpreter path and modification time (a failure is rechecked: the fix is usually
    an install that leaves the interpreter unchanged)."""
    if not python:
        return f"no worker Python is set; {FIX}"
    try:
        # Not the real path: a venv's python is a symlink to the base interpreter, and the
        # venv (pyvenv.cfg beside the link) is what decides whether torch imports.
        key = (os.path.abspath(python), os.stat(python).st_mtime_ns)
    except OSError:
        return f"worker Python {python} does not exist; {FIX}"
    if key in _checked:
        return None
    try:
        done = subprocess.run([python, "-m", "ddfho.worker", "--check"], stdin=subprocess.DEVNULL,
                              capture_output=True, text=True, errors="replace", timeout=timeout, env=worker_env())
    except subprocess.TimeoutExpired:
        return f"worker Python {python} did not finish its check within {timeout:g} s; {FIX}"
    except OSError as exc:
        return f"worker Python {python} cannot be started ({exc.strerror or exc}); {FIX}"
    if done.returncode != 0:
        lines = [ln.strip() for ln in (done.stderr or done.stdout).splitlines() if ln.strip()]
        what = lines[-1] if lines else f"exit code {done.returncode}"
        return f"worker Python {python} cannot run the ddfho worker ({what}); {FIX}"
    _checked.add(key)
    return None
