"""Ground-truth directed-distance-field (DDF) rays for one object (numpy).

All rays live in the hand's **normalised frame** (``x_n = (x_h - c) / 0.2``,
``c`` = index MCP + (0, -0.08, 0) m); the sampling domain is a ball fixed by the hand
only, never by the object's pose or scale. See ``docs/ddf-rays.md``.

- :mod:`~ddfho.ddf.casting`: :class:`RayCaster` (Embree through trimesh), first hit
  and distance per ray.
- :mod:`~ddfho.ddf.sampling`: the training ray mix (with near-miss and test-like
  kinds), ground truth, test-time rays, the per-kind draws of a training step.
- :mod:`~ddfho.ddf.dataset_rays`: more ray kinds for a synthetic dataset's cached
  rays (``ddfho rays DIR``).
- :mod:`~ddfho.ddf.symmetry`: planes across frames, mirrored ray sets.
- :mod:`~ddfho.ddf.frames`: object meshes into the normalised frame, unit conversion.
- :mod:`~ddfho.ddf.storage`: ``.npz`` ray files.
"""

from ddfho.ddf.casting import RayCaster
from ddfho.ddf.frames import (
    distances_to_metres,
    distances_to_normalised,
    hand_to_normalised_matrix,
    object_to_normalised,
)
from ddfho.ddf.rayset import (
    KIND_AIMED,
    KIND_NAMES,
    KIND_NEAR_MISS,
    KIND_OFFSET_AIMED,
    KIND_SPHERE_AIMED,
    KIND_SPHERE_INWARD,
    KIND_TANGENT,
    KIND_TEST_LIKE,
    KIND_UNIFORM,
    RaySet,
    cast_rayset,
)
from ddfho.ddf.sampling import (
    DEFAULT_MIX,
    NEAR_MISS_MIX,
    generate_ground_truth,
    grid_query_rays,
    query_rays,
    sample_training_rays,
)
from ddfho.ddf.storage import FORMAT_VERSION, load_rayset, save_rayset
from ddfho.ddf.symmetry import (
    mirror_chamfer,
    mirror_points,
    mirror_rays,
    mirror_rayset,
    mirrored_pairs,
    plane_in_frame,
)

__all__ = [
    "DEFAULT_MIX",
    "FORMAT_VERSION",
    "KIND_AIMED",
    "KIND_NAMES",
    "KIND_NEAR_MISS",
    "KIND_OFFSET_AIMED",
    "KIND_SPHERE_AIMED",
    "KIND_SPHERE_INWARD",
    "KIND_TANGENT",
    "KIND_TEST_LIKE",
    "KIND_UNIFORM",
    "NEAR_MISS_MIX",
    "RayCaster",
    "RaySet",
    "cast_rayset",
    "distances_to_metres",
    "distances_to_normalised",
    "generate_ground_truth",
    "grid_query_rays",
    "hand_to_normalised_matrix",
    "load_rayset",
    "mirror_chamfer",
    "mirror_points",
    "mirror_rays",
    "mirror_rayset",
    "mirrored_pairs",
    "object_to_normalised",
    "plane_in_frame",
    "query_rays",
    "sample_training_rays",
    "save_rayset",
]
