"""Ground-truth DDF ray casting throughput: Embree vs trimesh's pure-Python intersector.

On a bottle-like surface of revolution (~20K faces) in the hand's normalised frame:

- rays/s of :class:`ddfho.ddf.RayCaster` (Embree via trimesh + float64 distance) on
  ``--rays`` rays of the training mix, median of ``--trials``;
- rays/s of the bare Embree query (``intersects_first``, triangle ids only);
- rays/s of trimesh's pure-Python ``trimesh.ray.ray_triangle`` intersector (what the
  reference code used) on a ``--subset`` of the same rays, and how well both agree
  there (its hit locations are trimesh's own float64 computation);
- the time of a full ``generate_ground_truth`` (48K rays: sampling + casting).

    .venv/bin/python bench/ray_gt.py [--rays 1000000] [--subset 2000] [--trials 5]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import trimesh

from ddfho.ddf import RayCaster, generate_ground_truth, sample_training_rays

TARGET = 1_000_000  # rays/s, Embree


def bottle(sections: int = 128, profile_points: int = 80) -> trimesh.Trimesh:
    """A closed bottle-like solid of revolution about z, normalised units (1 = 0.2 m)."""
    z = np.linspace(-0.45, 0.45, profile_points)
    u = (z + 0.45) / 0.9  # 0 bottom .. 1 top
    body, neck = 0.17, 0.06
    shoulder = 0.5 * (1 + np.tanh((u - 0.68) / 0.05))
    r = body + (neck - body) * shoulder + 0.01 * np.sin(8 * np.pi * u) * (1 - shoulder)
    r[0] = r[-1] = 0.0  # close bottom and top on the axis
    line = np.column_stack([r, z])
    mesh = trimesh.creation.revolve(line, sections=sections)
    mesh.apply_translation([0.05, -0.1, 0.08])
    return mesh


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    import embreex
    import scipy

    try:
        from importlib.metadata import version

        embreex_v = version("embreex")
    except Exception:  # pragma: no cover
        embreex_v = getattr(embreex, "__version__", "?")
    return (f"{cpu}; {os.cpu_count()} logical cores ({usable} usable); {platform.system()} {platform.machine()}; "
            f"python {platform.python_version()}, numpy {np.__version__}, trimesh {trimesh.__version__}, "
            f"embreex {embreex_v}, scipy {scipy.__version__}")


def _median_time(fn, trials: int) -> float:
    fn()  # warm-up (builds the BVH on first use)
    times = []
    for _ in range(trials):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=1_000_000)
    ap.add_argument("--subset", type=int, default=2000)
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()

    print("machine:", machine())
    mesh = bottle()
    print(f"mesh: bottle-like revolve, {len(mesh.faces)} faces, watertight={mesh.is_watertight}, "
          f"extent {np.round(mesh.extents, 3).tolist()} normalised units")

    rays = sample_training_rays(mesh, np.random.default_rng(0), n=args.rays)
    o, d = rays.origins.astype(np.float64), rays.dirs.astype(np.float64)
    emb = RayCaster(mesh)
    t = _median_time(lambda: emb.cast(o, d), args.trials)
    hit, dist = emb.cast(o, d)
    rate = args.rays / t
    print(f"embree RayCaster.cast: {args.rays} rays (training mix, hit rate {hit.mean():.3f}) in {t:.3f} s "
          f"-> {rate:,.0f} rays/s (median of {args.trials}); target >= {TARGET:,} rays/s: "
          f"{'PASS' if rate >= TARGET else 'FAIL'}")
    raw = emb._intersector
    t_raw = _median_time(lambda: raw.intersects_first(o, d), args.trials)
    print(f"embree intersects_first alone (triangle ids, no distances): {args.rays / t_raw:,.0f} rays/s")

    # The reference code's way: trimesh's pure-Python intersector, float64 locations
    # computed by trimesh itself (independent of RayCaster's distance code).
    from trimesh.ray.ray_triangle import RayMeshIntersector

    k = min(args.subset, args.rays)
    pure = RayMeshIntersector(mesh)
    t0 = time.perf_counter()
    loc, ray_idx, _ = pure.intersects_location(o[:k], d[:k], multiple_hits=False)
    t_tri = time.perf_counter() - t0
    hit_t = np.zeros(k, dtype=bool)
    hit_t[ray_idx] = True
    dist_t = np.zeros(k)
    dist_t[ray_idx] = np.linalg.norm(loc - o[ray_idx], axis=1)
    print(f"pure-Python trimesh ray_triangle (intersects_location, first hit): {k} rays in {t_tri:.2f} s -> "
          f"{k / t_tri:,.0f} rays/s (extrapolated: {args.rays} rays would take {args.rays / (k / t_tri) / 60:.1f} min); "
          f"embree RayCaster is {rate / (k / t_tri):,.0f}x faster")
    agree = hit[:k] == hit_t
    both = hit[:k] & hit_t
    diff = np.abs(dist[:k][both] - dist_t[both])
    print(f"agreement on the {k}-ray subset: hit/miss {agree.mean() * 100:.2f} % ({(~agree).sum()} differ), "
          f"max |dist diff| on {both.sum()} common hits {diff.max() if both.any() else 0:.3g} normalised units")

    for n in (48000,):
        t_all = _median_time(lambda: generate_ground_truth(mesh, np.random.default_rng(1), n=n, caster=emb), args.trials)
        t_s = _median_time(lambda: sample_training_rays(mesh, np.random.default_rng(1), n=n), args.trials)
        print(f"generate_ground_truth, {n} rays: {t_all * 1e3:.1f} ms (sampling {t_s * 1e3:.1f} ms, "
              f"casting {max(t_all - t_s, 0) * 1e3:.1f} ms), median of {args.trials}")


if __name__ == "__main__":
    main()
