"""Seeds and generators accepted across ``ddfho.shapes``."""

from __future__ import annotations

import numpy as np

from ddfho.errors import DdfhoError


def as_generator(rng) -> tuple[np.random.Generator, int | None]:
    """(Generator, seed or None) from a non-negative int seed or a numpy Generator."""
    if isinstance(rng, np.random.Generator):
        return rng, None
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, (bool, np.bool_)):
        if rng < 0:
            raise DdfhoError(f"seed must be a non-negative integer, got {rng}; pass e.g. 0")
        return np.random.default_rng(int(rng)), int(rng)
    raise DdfhoError(f"rng must be an int seed or a numpy.random.Generator, got {type(rng).__name__}; pass e.g. 0")
