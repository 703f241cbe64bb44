"""Input checks shared by the geometry modules (private).

Shape checks are cheap and run on every call. Finite-value checks force a device
sync on GPU, so only the functions that take user numbers at a boundary (camera
construction, Blender conversion) run them.
"""

from __future__ import annotations

import torch

from ddfho.errors import DdfhoError


def as_tensor(x, name: str, like: torch.Tensor | None = None) -> torch.Tensor:
    """``x`` as a floating tensor (on ``like``'s device/dtype when given)."""
    if isinstance(x, torch.Tensor):
        t = x
        if not t.is_floating_point():
            t = t.to(like.dtype if like is not None else torch.get_default_dtype())
    else:
        try:
            t = torch.as_tensor(x, dtype=like.dtype if like is not None else None)
        except (TypeError, ValueError, RuntimeError) as exc:
            raise DdfhoError(f"{name} is not numeric ({exc}); pass a tensor or array of numbers") from None
        if not t.is_floating_point():
            t = t.to(torch.get_default_dtype())
    if like is not None and t.device != like.device:
        t = t.to(like.device)
    return t


def check_last(t: torch.Tensor, name: str, *sizes: int) -> None:
    """Raise unless ``t``'s trailing dims equal ``sizes`` (e.g. ``(..., 3)``)."""
    n = len(sizes)
    if t.dim() < n or tuple(t.shape[t.dim() - n:]) != sizes:
        want = "(..., " + ", ".join(str(s) for s in sizes) + ")"
        raise DdfhoError(f"{name} has shape {tuple(t.shape)}, expected {want}; reshape it to {want}")


def check_finite(t: torch.Tensor, name: str) -> None:
    """Raise if ``t`` holds NaN or infinity."""
    if not bool(torch.isfinite(t).all()):
        raise DdfhoError(f"{name} contains NaN or infinite values; fix the input that produced it")


def broadcast_batch(name_a: str, shape_a, name_b: str, shape_b) -> torch.Size:
    """``torch.broadcast_shapes`` with a :class:`DdfhoError` naming both inputs.

    Computed with numpy's rules (the same): ``torch.broadcast_shapes`` imports
    ``torch.fx.experimental.symbolic_shapes`` on first use, about 0.5 s of every start."""
    import numpy as np

    try:
        return torch.Size(np.broadcast_shapes(tuple(shape_a), tuple(shape_b)))
    except ValueError:
        raise DdfhoError(
            f"leading dims of {name_a} {tuple(shape_a)} and {name_b} {tuple(shape_b)} do not broadcast; "
            "give them matching batch dims (or size-1 dims)"
        ) from None
