"""Ground truth of one object as stored arrays (the synthetic format's ``rays.npz``
keys): the training ray mix cast with Embree, plus mirrored pairs for a symmetric
object.  Shared by ``ddfho synth`` and the readers of other datasets."""

from __future__ import annotations

import numpy as np
import trimesh

from ddfho.ddf.casting import RayCaster
from ddfho.ddf.sampling import generate_ground_truth
from ddfho.ddf.symmetry import mirrored_pairs
from ddfho.errors import DdfhoError


def ground_truth_arrays(mesh_n: trimesh.Trimesh, rng: np.random.Generator, n: int, plane=None,
                        n_pairs: int = 0, caster: RayCaster | None = None) -> dict[str, np.ndarray]:
    """``origins, dirs, kind, hit, dist`` and, when ``plane`` (normal, offset in the
    normalised frame) is given, ``sym_{a,b}_{origins,dirs,hit,dist}`` with up to
    ``n_pairs`` pairs (halved while too few rays mirror back into the domain)."""
    caster = caster or RayCaster(mesh_n)
    rays = generate_ground_truth(mesh_n, rng, n=n, caster=caster)
    out = {"origins": rays.origins, "dirs": rays.dirs, "kind": rays.kind, "hit": rays.hit, "dist": rays.dist}
    k = int(n_pairs) if plane is not None else 0
    while k >= 16:
        try:
            b1, b2 = mirrored_pairs(rays, plane, rng, k, caster)
        except DdfhoError:  # a plane far off the domain's centre mirrors few rays inside it
            k //= 2
            continue
        for tag, b in (("a", b1), ("b", b2)):
            out.update({f"sym_{tag}_origins": b.origins, f"sym_{tag}_dirs": b.dirs,
                        f"sym_{tag}_hit": b.hit, f"sym_{tag}_dist": b.dist})
        break
    return out
