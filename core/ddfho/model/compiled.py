"""Optional ``torch.compile`` of the model's per-ray geometry, for training only.

The per-ray geometry around the MLP (the 2-D ray's projection and its bilinear taps into
the feature table, the hand features) is parameter-free, needs no gradient, and on CPU
is a long chain of small element-wise kernels over (N, ...) arrays; inductor fuses it
into a few loops (about a third of its eager time per step, docs/BENCHMARKS.md). It is
switched on by ``train.compile`` (``DDFHO.compile_geometry``) and never on the inference
path, whose imports stay free of ``torch._dynamo`` (tests/worker/test_lean_imports.py):
``torch.compile`` is called on the first compiled step, not at import.

Compilation is traced with dynamic shapes (the number of queried rays changes from batch
to batch, as only weighted mirrored pairs are queried), so one compilation serves a run;
it costs tens of seconds on 2 cores at the first step. If it fails (no C++ compiler, an
unsupported torch), a one-line warning is logged and the eager functions are used, which
compute the same values.
"""

from __future__ import annotations

import logging
from typing import Callable

log = logging.getLogger(__name__)


class MaybeCompiled:
    """``fn`` compiled on first call (dynamic shapes), falling back to ``fn`` for good on any error."""

    def __init__(self, fn: Callable) -> None:
        self.fn = fn
        self._compiled: Callable | None = None
        self.failed = False

    def __call__(self, *args, **kwargs):
        if self.failed:
            return self.fn(*args, **kwargs)
        try:
            if self._compiled is None:
                import torch

                self._compiled = torch.compile(self.fn, dynamic=True)
            return self._compiled(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - any compiler failure: the eager function is the same function
            self.failed = True
            log.warning("torch.compile of %s failed (%s: %s); using the eager function", self.fn.__name__,
                        type(exc).__name__, str(exc).splitlines()[0] if str(exc) else "")
            return self.fn(*args, **kwargs)


_REGISTRY: dict[Callable, MaybeCompiled] = {}


def compiled(fn: Callable) -> MaybeCompiled:
    """The process's one :class:`MaybeCompiled` of ``fn`` (so every model and deep copy shares one compilation)."""
    if fn not in _REGISTRY:
        _REGISTRY[fn] = MaybeCompiled(fn)
    return _REGISTRY[fn]
