"""The default model: a checkpoint shipped inside the package, used when none is given."""

from __future__ import annotations

from pathlib import Path

from ddfho.errors import DdfhoError

#: Where the shipped checkpoint lives (package data, see pyproject.toml).
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "models" / "default.pt"


def default_checkpoint() -> Path | None:
    """The shipped default checkpoint, or None when it is not installed."""
    return DEFAULT_CHECKPOINT if DEFAULT_CHECKPOINT.is_file() else None


def resolve_checkpoint(checkpoint: str | Path | None) -> Path:
    """``checkpoint`` as a Path, or the default model when it is None."""
    if checkpoint is not None:
        return Path(checkpoint)
    found = default_checkpoint()
    if found is None:
        raise DdfhoError("no checkpoint given and no default model is installed; pass a checkpoint "
                         "(`ddfho reconstruct --checkpoint CK`, or Checkpoint in the Blender add-on's panel or preferences)")
    return found
