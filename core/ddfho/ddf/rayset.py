"""The :class:`RaySet` container and the ray-kind codes.

A ray set lives in the hand's **normalised frame** (``x_n = (x_h - c) / 0.2``, see
``docs/conventions.md``); distances are normalised units (``x 0.2`` for metres,
:func:`ddfho.ddf.frames.distances_to_metres`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ddfho.errors import DdfhoError

#: (a) origin uniform in the ball, direction uniform on the sphere.
KIND_UNIFORM = 0
#: (b) origin uniform in the ball, aimed at a (jittered) surface point.
KIND_AIMED = 1
#: (c) near-tangent ray through a surface point, origin some distance before it.
KIND_TANGENT = 2
#: (d) origin on the bounding sphere, aimed at a (jittered) surface point.
KIND_SPHERE_AIMED = 3
#: test-time only: origin on the bounding sphere, pointing into the ball (no mesh used).
KIND_SPHERE_INWARD = 4
#: near miss: a tangent ray shifted off the surface by a chosen offset along the normal,
#: starting where it enters the ball (misses a convex object by exactly that offset).
KIND_NEAR_MISS = 5
#: origin on the bounding sphere, aimed at a surface point moved outward along its normal.
KIND_OFFSET_AIMED = 6
#: like the orthographic test grids: origin on the bounding sphere, direction -v for a
#: view v uniform on the sphere, the ray uniform over the ball's silhouette disc (no mesh used).
KIND_TEST_LIKE = 7

KIND_NAMES = ("uniform", "aimed", "tangent", "sphere_aimed", "sphere_inward", "near_miss", "offset_aimed",
              "test_like")
#: The kinds of the original training mix (a)-(d), as every dataset made before the
#: near-miss kinds stores them.
ORIGINAL_KINDS = (KIND_UNIFORM, KIND_AIMED, KIND_TANGENT, KIND_SPHERE_AIMED)
#: Kinds a training mix may name (all but the test-time ``sphere_inward``).
TRAINING_KIND_NAMES = tuple(n for n in KIND_NAMES if n != "sphere_inward")


@dataclass
class RaySet:
    """Rays in the normalised frame, with their ground truth once cast.

    Attributes:
        origins: (N, 3) float32 ray origins ``P``, normalised units.
        dirs: (N, 3) float32 unit directions ``theta``.
        kind: (N,) uint8 ray kind (``KIND_*``; 0..3 the original training mix, 4
            test-time, 5..7 near-miss and test-like training kinds).
        hit: (N,) bool visibility ``xi`` (the ray meets the surface at some
            ``t >= t_min``), or None before casting.
        dist: (N,) float32 distance ``D`` from ``P`` to the first hit, normalised
            units; **0 for misses**. None before casting.
        domain_radius: radius of the sampling ball around the normalised origin
            (normalised units; 1.0 = 0.2 m).
    """

    origins: np.ndarray
    dirs: np.ndarray
    kind: np.ndarray
    hit: np.ndarray | None = None
    dist: np.ndarray | None = None
    domain_radius: float = 1.0

    def __post_init__(self):
        self.origins = np.ascontiguousarray(self.origins, dtype=np.float32)
        self.dirs = np.ascontiguousarray(self.dirs, dtype=np.float32)
        self.kind = np.ascontiguousarray(self.kind, dtype=np.uint8)
        n = len(self.origins)
        if self.origins.ndim != 2 or self.origins.shape[1] != 3:
            raise DdfhoError(f"RaySet origins has shape {self.origins.shape}, expected (N, 3)")
        if self.dirs.shape != self.origins.shape:
            raise DdfhoError(f"RaySet dirs has shape {self.dirs.shape}, expected {self.origins.shape} like origins")
        if self.kind.shape != (n,):
            raise DdfhoError(f"RaySet kind has shape {self.kind.shape}, expected ({n},)")
        if (self.hit is None) != (self.dist is None):
            raise DdfhoError("RaySet needs both hit and dist, or neither; cast the rays to get both")
        if self.hit is not None:
            self.hit = np.ascontiguousarray(self.hit, dtype=bool)
            self.dist = np.ascontiguousarray(self.dist, dtype=np.float32)
            if self.hit.shape != (n,) or self.dist.shape != (n,):
                raise DdfhoError(
                    f"RaySet hit/dist have shapes {self.hit.shape}/{self.dist.shape}, expected ({n},) each"
                )
        self.domain_radius = float(self.domain_radius)

    def __len__(self) -> int:
        return len(self.origins)

    @property
    def has_gt(self) -> bool:
        """True once ``hit`` and ``dist`` are filled in."""
        return self.hit is not None

    def subset(self, index) -> RaySet:
        """The rays selected by ``index`` (integer array, slice or boolean mask)."""
        return RaySet(
            self.origins[index], self.dirs[index], self.kind[index],
            None if self.hit is None else self.hit[index],
            None if self.dist is None else self.dist[index],
            self.domain_radius,
        )

    def with_gt(self, hit, dist) -> RaySet:
        """A copy of these rays carrying ``hit``/``dist`` (misses' ``dist`` is set to 0)."""
        hit = np.asarray(hit, dtype=bool)
        dist = np.where(hit, np.asarray(dist, dtype=np.float64), 0.0)
        return RaySet(self.origins, self.dirs, self.kind, hit, dist, self.domain_radius)

    def counts(self) -> dict[str, int]:
        """Number of rays of each kind present, by name."""
        c = np.bincount(self.kind, minlength=len(KIND_NAMES))
        return {KIND_NAMES[k]: int(c[k]) for k in range(len(c)) if c[k] and k < len(KIND_NAMES)}


def cast_rayset(rays: RaySet, caster) -> RaySet:
    """Ground truth for ``rays`` with a :class:`~ddfho.ddf.casting.RayCaster` (or a mesh).

    The float32 stored rays are what gets cast (upcast to float64), so the stored
    ground truth matches the stored rays exactly.
    """
    from ddfho.ddf.casting import RayCaster

    if not isinstance(caster, RayCaster):
        caster = RayCaster(caster)
    hit, dist = caster.cast(rays.origins, rays.dirs)
    return rays.with_gt(hit, dist)
