"""Broken user meshes made watertight: seconds and Chamfer (fraction of the extent)
per case, ddfho's repair + volumetric rebuild beside point-cloud-utils'
``make_mesh_watertight`` (the Manifold algorithm) on the same light-repaired mesh.

    .venv/bin/python bench/watertight.py                  # the comparison table
    .venv/bin/python bench/watertight.py --ours-only      # ddfho's path: wall and CPU seconds
    .venv/bin/python bench/watertight.py --check DS DIR   # the objects stored by
        `ddfho synth --objects DIR --out DS` against the cases they were made from

The cases are made by tests/shapes/broken_meshes.py (`python tests/shapes/broken_meshes.py DIR`
writes the folder for the acceptance run).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "shapes"))
from broken_meshes import CASES, chamfer_fraction  # noqa: E402


def _ours(mesh):
    from ddfho.shapes.repair import repair
    from ddfho.shapes.watertight import rebuild_reason, rebuild_watertight

    m = repair(mesh)
    reason = rebuild_reason(m)
    return (rebuild_watertight(m, reason)[0] if reason else m), reason


def _pcu(mesh, resolution: int):
    import point_cloud_utils as pcu

    from ddfho.shapes.repair import repair

    m = repair(mesh)
    v, f = pcu.make_mesh_watertight(np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int32),
                                    resolution=resolution)
    return trimesh.Trimesh(v, f, process=True)


def ours_only() -> None:
    """Wall and CPU seconds (all threads of this process) of ddfho's path per case."""
    print(f"# {platform.node()}, {os.cpu_count()} CPUs (shared machine: wall seconds are noisy, CPU seconds less so)")
    print("| case | rebuilt? | wall s | CPU s | Chamfer % | faces |")
    print("|---|---|---|---|---|---|")
    for name, make in CASES.items():
        mesh, reference = make()
        w0, c0 = time.perf_counter(), time.process_time()
        ours, reason = _ours(mesh)
        w1, c1 = time.perf_counter(), time.process_time()
        print(f"| {name} | {reason or 'no'} | {w1 - w0:.1f} | {c1 - c0:.1f} | "
              f"{100 * chamfer_fraction(ours.vertices, ours.faces, mesh, reference):.2f} | {len(ours.faces)} |", flush=True)


def compare(resolution: int) -> None:
    print(f"# {platform.node()}, {os.cpu_count()} CPUs (shared machine: seconds are noisy)")
    print("| case | ddfho: rebuilt? | s | Chamfer % | closed | faces | pcu Manifold: s | Chamfer % | closed | faces |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, make in CASES.items():
        mesh, reference = make()
        t0 = time.perf_counter()
        ours, reason = _ours(mesh)
        t1 = time.perf_counter()
        lib = _pcu(mesh, resolution)
        t2 = time.perf_counter()
        row = [name, reason or "no (light repair)", f"{t1 - t0:.1f}",
               f"{100 * chamfer_fraction(ours.vertices, ours.faces, mesh, reference):.2f}",
               str(ours.is_watertight and ours.is_winding_consistent), str(len(ours.faces)), f"{t2 - t1:.1f}",
               f"{100 * chamfer_fraction(lib.vertices, lib.faces, mesh, reference):.2f}", str(lib.is_watertight),
               str(len(lib.faces))]
        print("| " + " | ".join(row) + " |", flush=True)


def check(dataset: Path, folder: Path) -> int:
    """Chamfer of every object stored in ``dataset`` against its case; 1 if any >= 1 %."""
    from ddfho.data.sample_format import finished_samples, read_sample

    seen, worst = {}, 0.0
    failures = sorted((dataset / "failures").glob("*.json"))
    for index in sorted(finished_samples(dataset)):
        meta = read_sample(dataset, index, images=False, rays=False).meta["object"]
        name = Path(meta["source"]).stem
        if name in seen or name not in CASES:
            continue
        stored = trimesh.load(dataset / meta["mesh"], process=False)
        mesh, reference = CASES[name]()
        T = np.asarray(meta["file_to_object"])
        moved = trimesh.Trimesh(mesh.vertices @ T[:3, :3].T + T[:3, 3], mesh.faces, process=False)
        c = chamfer_fraction(stored.vertices, stored.faces, moved, reference @ T[:3, :3].T + T[:3, 3])
        seen[name] = c
        worst = max(worst, c)
        print(f"{name:24s} rebuilt={meta.get('rebuilt')!s:18s} closed={stored.is_watertight!s:5s} "
              f"faces={len(stored.faces):6d} Chamfer={100 * c:.2f} % of the extent")
    missing = sorted(set(CASES) - set(seen))
    print(f"{len(seen)} objects checked, worst {100 * worst:.2f} %; {len(failures)} failed samples; "
          f"cases without a sample: {missing or 'none'}")
    for f in failures:
        print("  failed:", json.loads(f.read_text())["error"])
    return int(worst >= 0.01 or bool(failures) or bool(missing))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", nargs=2, metavar=("DATASET", "OBJECTS"))
    parser.add_argument("--pcu-resolution", type=int, default=20000, help="make_mesh_watertight's leaf count")
    parser.add_argument("--ours-only", action="store_true", help="ddfho's path only, wall and CPU seconds")
    args = parser.parse_args()
    if args.check:
        return check(Path(args.check[0]), Path(args.check[1]))
    if args.ours_only:
        ours_only()
        return 0
    compare(args.pcu_resolution)
    return 0


if __name__ == "__main__":
    sys.exit(main())
