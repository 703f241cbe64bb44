"""``generate``: one randomised, watertight procedural object of a category."""

from __future__ import annotations

from ddfho.shapes.categories import SIZE_RANGES, canonical_category
from ddfho.shapes.object_mesh import ObjectMesh
from ddfho.shapes.seeding import as_generator
from ddfho.shapes.symmetry import find_symmetry


def generate(category: str, rng, instance_id: str | None = None) -> ObjectMesh:
    """A procedural object of ``category`` in its canonical frame (``docs/shapes.md``).

    Args:
        category: one of :data:`ddfho.shapes.CATEGORIES` (``"remote_control"`` is
            accepted for ``"remote"``).
        rng: int seed (same seed -> byte-identical mesh) or numpy Generator (consumed;
            the mesh equals the one for the seed the Generator was made from).
        instance_id: stored as is; default ``"<category>-<seed>"``, or a hex tag drawn
            from the Generator after building.

    Returns:
        :class:`ObjectMesh` with vertices (V, 3) float64 metres (bounding box centred at
        the origin, largest extent inside ``SIZE_RANGES[category]``), faces (F, 3) int64
        (closed, outward), and its mirror :class:`Symmetry`.
    """
    from ddfho.shapes.procedural import BUILDERS
    from ddfho.shapes.procedural.finish import finish

    category = canonical_category(category)
    gen, seed = as_generator(rng)
    lo, hi = SIZE_RANGES[category]
    size = float(gen.uniform(lo, hi))
    vertices, faces = finish(BUILDERS[category](gen, size), size)
    if instance_id is None:
        instance_id = f"{category}-{seed}" if seed is not None else f"{category}-{int(gen.integers(2**32)):08x}"
    return ObjectMesh(
        vertices=vertices,
        faces=faces,
        category=category,
        instance_id=str(instance_id),
        symmetry=find_symmetry(vertices, faces),
        source="procedural",
    )
