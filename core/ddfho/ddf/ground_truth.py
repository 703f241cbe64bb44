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


#: The stored per-ray keys of a ground-truth file (the mirrored pairs are kept aside).
RAY_KEYS = ("origins", "dirs", "kind", "hit", "dist")


def kind_counts(arrays: dict) -> dict[str, int]:
    """Rays of each kind stored in ``arrays`` (``rays.npz`` keys), by kind name."""
    from ddfho.ddf.rayset import KIND_NAMES

    c = np.bincount(np.asarray(arrays["kind"], dtype=np.int64), minlength=len(KIND_NAMES))
    return {KIND_NAMES[k]: int(c[k]) for k in range(len(KIND_NAMES)) if c[k]}


def extend_ground_truth(arrays: dict, mesh_n: trimesh.Trimesh, counts: dict[str, int], seed,
                        redo: bool = False, caster: RayCaster | None = None) -> tuple[dict, list[str]]:
    """``arrays`` (``rays.npz`` keys) with rays of more kinds, cast on ``mesh_n``.

    Args:
        arrays: stored ground truth (``origins, dirs, kind, hit, dist`` and any other
            keys, e.g. mirrored pairs, which are kept as they are).
        mesh_n: the object in the normalised frame.
        counts: kind name -> number of rays wanted (training kinds only).
        seed: sequence of ints; kind ``k``'s rays come from
            ``np.random.default_rng([*seed, 100 + k])``, so they do not depend on
            which other kinds are added or in what order.
        redo: redraw a kind even when ``arrays`` already holds at least that many.

    Returns:
        the new arrays and the names of the kinds (re)drawn. Rays of other kinds keep
        their order and values exactly (the original mix draws the very same rays);
        rays of a (re)drawn kind are removed and the new ones appended, shuffled.
    """
    from ddfho.ddf.rayset import KIND_NAMES, TRAINING_KIND_NAMES, cast_rayset
    from ddfho.ddf.sampling import sample_training_rays

    have = kind_counts(arrays)
    bad = sorted(set(counts) - set(TRAINING_KIND_NAMES))
    if bad:
        raise DdfhoError(f"cannot add ray kinds {bad}; training kinds are {', '.join(TRAINING_KIND_NAMES)}")
    todo = [name for name, n in counts.items() if int(n) > 0 and (redo or have.get(name, 0) < int(n))]
    if not todo:
        return arrays, []
    caster = caster or RayCaster(mesh_n)
    codes = [KIND_NAMES.index(name) for name in todo]
    keep = ~np.isin(np.asarray(arrays["kind"]), codes)
    parts = {k: [np.asarray(arrays[k])[keep]] for k in RAY_KEYS}
    for name, code in zip(todo, codes):
        rng = np.random.default_rng([*(int(s) for s in seed), 100 + code])
        rays = cast_rayset(sample_training_rays(mesh_n, rng, n=int(counts[name]), mix={name: 1.0}), caster)
        for k in RAY_KEYS:
            parts[k].append(getattr(rays, k))
    out = dict(arrays)
    out.update({k: np.concatenate(v) for k, v in parts.items()})
    return out, todo
