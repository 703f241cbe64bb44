"""Evaluation: ``ddfho evaluate --checkpoint CK --data DIR --split test``.

For every sample: reconstruct from the model's inputs only (:mod:`ddfho.recon`),
then compare with the ground-truth object surface in the **hand frame, metres, no
alignment** (IHOI convention, ``docs/metrics.md``): Chamfer distance (reported x1e4)
and F-score at 5 and 10 mm, both on the DDF point cloud itself ("points") and on
points sampled on the extracted mesh ("mesh"), and the mesh's normal angle to the true
surface (``normal_deg``, smoothness, :func:`ddfho.metrics.normal_angle`).  The mesh is
cut back where it enters the (observed) hand, as ``ddfho reconstruct`` does.  Writes
``report.json``,
``report.md`` and ``report.png`` (per-category bars) and a per-sample CSV.

The model is given the true hand pose (``hand_source="true"``), optionally with
``pose_noise``, or the pose detected and fitted in the photo (``"detected"``,
:mod:`ddfho.evaluation_hand`: samples without a hand found count as empty predictions;
the report adds the detection rate, each stage's share and the keypoint errors).
"""

from __future__ import annotations

import csv
import json
import os
import time
from contextlib import closing
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError
from ddfho.io_utils import atomic_path, hold_folder_lock
from ddfho.stop_signals import StopRequest

N_SURFACE = 12000
#: How often (seconds) a pooled evaluation looks whether SIGTERM or Ctrl-C asked it to stop.
STOP_POLL_SECONDS = 0.5


class EvaluationStopped(Exception):
    """SIGTERM or Ctrl-C stopped an evaluation after ``done`` of its ``total`` samples (their
    rows are kept in the report folder's partial file: rerunning the same call goes on)."""

    def __init__(self, signal_name: str, done: int, total: int):
        super().__init__(f"stopped by {signal_name}; {done} of {total} samples are done: rerun the same command "
                         "to resume")
        self.signal, self.done, self.total = signal_name, done, total


def evaluate(checkpoint: str | Path, data_dir: str | Path, out_dir: str | Path, split: str = "test",
             pose_noise: float = 0.0, limit: int | None = None, quality: str = "normal", device: str = "cpu",
             progress: bool = True, data_kind: str = "auto", hand=None, seed: int = 0,
             meshing: str = "poisson", every: int = 1, hand_source: str = "true", detector=None,
             workers: int = 1) -> dict:
    """Evaluate ``checkpoint`` on a split (module docstring); ``meshing``: "poisson" (the
    default), "fusion" or "closing" (the earlier meshings, for comparison); ``every``: score only
    every ``every``-th sample of the split (a documented subset, e.g. 4), then ``limit``;
    ``hand_source``: "true" or "detected" (:mod:`ddfho.evaluation_hand`), ``detector`` a
    :class:`ddfho.handpose.detect.HandDetector` for "detected" (default: a new one);
    ``workers``: processes that score samples side by side, each with its share of the CPU's
    threads (a sample's scores are those one process gives at that thread count; a resumed
    run may use another count)."""
    from ddfho.checkpoint import load_model
    from ddfho.data.factory import build_dataset, scoring_config
    from ddfho.evaluation_hand import check_hand_source
    from ddfho.recon.reconstruct import Reconstructor
    from ddfho.reports import summarise, write_report

    detected = check_hand_source(hand_source, pose_noise) == "detected"
    model, cfg = load_model(checkpoint, map_location=device)
    dataset = build_dataset(data_dir, split, scoring_config(cfg), train=False, kind=data_kind, hand=hand,
                            pose_noise=pose_noise, seed=seed)
    every, workers = int(every), int(workers)
    if every < 1:
        raise DdfhoError(f"every must be a positive sample stride, got {every}")
    if workers < 1:
        raise DdfhoError(f"workers must be at least 1, got {workers}")
    if workers > 1 and detector is not None:
        raise DdfhoError("a hand detector object cannot be shared with worker processes: leave detector unset "
                         "(each worker makes its own) or use workers=1")
    indices = list(range(0, len(dataset), every))
    n = len(indices) if limit is None else min(limit, len(indices))
    if n == 0:
        raise DdfhoError(f"{data_dir} has no '{split}' samples to evaluate")
    recon = Reconstructor(model, cfg, quality=quality, device=device, meshing=meshing)
    out = Path(out_dir)
    with closing(hold_folder_lock(out, "evaluation")):  # one evaluation per report folder (made if missing)
        stat = Path(checkpoint).stat()
        signature = {"checkpoint": str(Path(checkpoint).resolve()), "checkpoint_bytes": stat.st_size,
                     "checkpoint_mtime_ns": stat.st_mtime_ns, "data": str(Path(data_dir).resolve()),
                     "split": split, "quality": quality, "pose_noise": pose_noise, "seed": seed,
                     "meshing": meshing, "every": every}
        if detected:  # only then: a true-pose run keeps its signature (and resumes) as before
            signature["hand"] = "detected"
        partial = _Partial(out / PARTIAL_NAME, signature)
        rows = partial.rows()
        if len(kept := rows_still_valid(rows, dataset, indices)) < len(rows):
            rows = kept
            partial.keep(rows)
        todo = indices[len(rows):n]
        hands = None
        if detected and todo:
            from ddfho.evaluation_hand import DetectedHands

            hands = DetectedHands(detector, hand=hand)  # a missing mediapipe stops here, before any sample
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n, initial=min(len(rows), n), unit="sample", desc=f"evaluate {split}",
                       dynamic_ncols=True)
        with StopRequest("stopping after the sample in progress") as stop:
            if workers > 1 and len(todo) > 1:
                settings = {"checkpoint": str(checkpoint), "data_dir": str(data_dir), "split": split,
                            "quality": quality, "device": device, "meshing": meshing, "data_kind": data_kind,
                            "hand": hand, "pose_noise": pose_noise, "seed": seed, "detected": detected}
                scored = _scored_in_pool(todo, settings, workers, stop)
            else:
                scorer = _SampleScorer(recon, dataset, hands)
                scored = (scorer(i) for i in todo)
            for row in scored:  # in the split's order, so that the partial file stays a prefix of it
                rows.append(row)
                partial.append(row)
                if bar is not None:
                    bar.update(1)
                if stop.signal is not None:
                    break
            scored.close()  # a pool is left (its workers ended) before the stop is reported
        if bar is not None:
            bar.close()
        if stop.signal is not None and len(rows) < n:
            raise EvaluationStopped(stop.signal, len(rows), n)
        rows = rows[:n]

        with atomic_path(out / "samples.csv") as tmp, open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        name = "DDF-HO" if cfg.model.kind == "ddf" else "SDF baseline"
        results = {}
        for source in ("mesh", "points"):
            prefix = source + "_"
            per = [{"category": r["category"], **{k[len(prefix):]: v for k, v in r.items() if k.startswith(prefix)}}
                   for r in rows]
            results[source] = summarise(per)
        title = f"{name} on {Path(data_dir).name}/{split}" + (f", pose noise {pose_noise}" if pose_noise else "")
        extra = extra_md = None
        if detected:
            from ddfho.evaluation_hand import detection_markdown, detection_summary

            title += ", detected hand pose"
            extra = {"hand_detection": detection_summary(rows)}
            extra_md = detection_markdown(extra["hand_detection"])
            found = [r for r in rows if r.get("hand_found")]
            if found:  # for reading only: the scores of the samples whose hand was found
                extra["hand_detection"]["found_only"] = {
                    source: summarise([{"category": r["category"], **{k[len(source) + 1:]: v for k, v in r.items()
                                                                     if k.startswith(source + "_")}}
                                       for r in found])["overall"] for source in ("mesh", "points")}
        paths = write_report(out, results["mesh"], title=title, name=name,
                             methods={f"{name} (DDF points)": results["points"]} if cfg.model.kind == "ddf" else None,
                             extra=extra, extra_md=extra_md)
        partial.remove()
        result = {"summary": results, "paths": {k: str(v) for k, v in paths.items()}, "samples": n}
        if extra:
            result.update(extra)
        return result


class _SampleScorer:
    """Reconstructs one sample of ``dataset`` with ``recon`` and scores it against the true
    object: ``scorer(i)`` is the sample's row of ``samples.csv``. ``hands``: a
    :class:`ddfho.evaluation_hand.DetectedHands` for the detected pose, None for the true one."""

    def __init__(self, recon, dataset, hands=None):
        self.recon, self.dataset, self.hands = recon, dataset, hands

    def __call__(self, i: int) -> dict:
        from ddfho.metrics import evaluate_points, normal_angle, sample_surface
        from ddfho.recon.hygiene import hand_mesh_normalised

        recon, dataset, hands = self.recon, self.dataset, self.hands
        start = time.perf_counter()
        if hands is None:
            item = dataset.get(i, extras=False)
            row = {"index": int(item["index"]), "category": dataset.category_name(i)}
        else:  # the hand detected in the photo (None: none found) instead of the true one
            rec = dataset.record(i)
            observed, found = hands.observe(rec, dataset.builder.hand)
            row = {"index": int(rec.index), "category": dataset.category_name(i), **found}
        gt_v, gt_f, cam_to_hand = dataset.ground_truth(i)
        gt = sample_surface(gt_v, gt_f, n=N_SURFACE, seed=i)
        try:
            if hands is None:
                r = recon(item, hand=hand_mesh_normalised(dataset.builder, dataset.observed_record(i)))
            else:
                r = _reconstruct_observed(recon, dataset.builder, observed, rec)
            # through the camera frame into the true hand frame (equal to r.*_hand without pose noise)
            mesh_v = r.vertices_camera @ cam_to_hand[:3, :3].T + cam_to_hand[:3, 3]
            on_points = evaluate_points(_scored_points(r.points_camera, cam_to_hand, i), gt)
            on_mesh = evaluate_points(sample_surface(mesh_v, r.faces, n=N_SURFACE, seed=i), gt)
            on_mesh["normal_deg"] = normal_angle(mesh_v, r.faces, gt_v, gt_f, n=N_SURFACE, seed=i)
        except DdfhoError:  # no mesh (or no hand found): the mesh scores as an empty prediction
            on_mesh = {**evaluate_points(np.zeros((0, 3)), gt), "normal_deg": None}  # left out of the mean
            # the points are scored on their own: a meshing that fails must not zero them
            pts = np.zeros((0, 3)) if hands is not None else _points_without_mesh(recon, item)
            on_points = evaluate_points(_scored_points(pts, cam_to_hand, i), gt)
        row.update({f"points_{k}": v for k, v in on_points.items()})
        row.update({f"mesh_{k}": v for k, v in on_mesh.items()})
        row["seconds"] = time.perf_counter() - start
        return row


#: A pool worker's scorer (:func:`_init_pool_scorer` makes it), or the error that kept it
#: from being made (raised at the worker's first sample: a pool would restart a worker
#: whose start fails, over and over).
_POOL_SCORER: _SampleScorer | BaseException | None = None


def _init_pool_scorer(settings: dict, threads: int) -> None:
    """A pool worker's start: its own model, dataset and reconstructor (and hand detector),
    ``threads`` torch threads. Ctrl-C reaches the whole process group; the main process
    alone handles it (leaving the pool ends the workers), so a worker ignores SIGINT."""
    import signal

    import torch

    from ddfho.checkpoint import load_model
    from ddfho.data.factory import build_dataset, scoring_config
    from ddfho.recon.reconstruct import Reconstructor

    global _POOL_SCORER
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(threads)
    s = settings
    try:
        model, cfg = load_model(s["checkpoint"], map_location=s["device"])
        dataset = build_dataset(s["data_dir"], s["split"], scoring_config(cfg), train=False, kind=s["data_kind"],
                                hand=s["hand"], pose_noise=s["pose_noise"], seed=s["seed"])
        hands = None
        if s["detected"]:
            from ddfho.evaluation_hand import DetectedHands

            hands = DetectedHands(None, hand=s["hand"])
        recon = Reconstructor(model, cfg, quality=s["quality"], device=s["device"], meshing=s["meshing"])
        _POOL_SCORER = _SampleScorer(recon, dataset, hands)
    except Exception as e:  # noqa: BLE001 - handed to the main process with the first sample
        _POOL_SCORER = e


def _score_in_pool_worker(i: int) -> dict:
    if isinstance(_POOL_SCORER, BaseException):
        raise _POOL_SCORER
    return _POOL_SCORER(i)


def _scored_in_pool(todo: list[int], settings: dict, workers: int, stop: StopRequest):
    """The rows of the samples ``todo`` (split positions), in that order, scored by
    ``workers`` spawned processes (each with ``cpu_count // workers`` torch threads, at
    least 1); ends early once ``stop`` is asked (within :data:`STOP_POLL_SECONDS`, even when
    a signal to the whole process group killed the workers, whose samples a pool would wait
    for forever). Leaving the generator (the end, an error, Ctrl-C) ends the workers."""
    import multiprocessing as mp

    workers = min(workers, len(todo))
    threads = max(1, (os.cpu_count() or 1) // workers)
    with mp.get_context("spawn").Pool(workers, initializer=_init_pool_scorer, initargs=(settings, threads)) as pool:
        results = pool.imap(_score_in_pool_worker, todo)
        for _ in todo:
            while True:
                try:
                    row = results.next(timeout=STOP_POLL_SECONDS if stop.signal is None else 0)
                    break
                except mp.TimeoutError:
                    if stop.signal is not None:
                        return
            yield row


def _scored_points(points_camera: np.ndarray, cam_to_hand: np.ndarray, seed: int) -> np.ndarray:
    """(M, 3) the prediction's points in the true hand frame (metres), at most
    :data:`N_SURFACE` of them (a reproducible random subset)."""
    pts = np.asarray(points_camera, dtype=np.float64).reshape(-1, 3) @ cam_to_hand[:3, :3].T + cam_to_hand[:3, 3]
    if len(pts) > N_SURFACE:
        pts = pts[np.random.default_rng(seed).choice(len(pts), N_SURFACE, replace=False)]
    return pts


def _points_without_mesh(recon, item) -> np.ndarray:
    """(M, 3) camera-frame points of ``item`` when its mesh could not be made (none when
    the model found no surface at all)."""
    from ddfho.data import batch as keys

    try:
        points_n = recon.surface_points_n(item)
    except DdfhoError:
        return np.zeros((0, 3))
    n2c = item[keys.NORM_TO_CAM].double().numpy()
    return points_n @ n2c[:3, :3].T + n2c[:3, 3]


def _reconstruct_observed(recon, builder, observed, true_record):
    """Reconstruct from ``observed`` (the record with a detected hand; None: no hand was
    found, which raises DdfhoError so the sample is scored as an empty prediction), the
    result's camera frame made that of ``true_record``'s ground truth: the model sees a
    left hand mirrored, and :meth:`ddfho.data.items.HandObjectDataset.ground_truth`
    mirrors a left sample, so a detected side that differs from the true one is mirrored back."""
    from dataclasses import replace as with_values

    from ddfho.hand.mirror import mirror_faces, mirror_points
    from ddfho.recon.hygiene import hand_mesh_normalised

    if observed is None:
        raise DdfhoError("no hand found in the photo")
    item, _ = builder.inputs(observed)
    r = recon(item, hand=hand_mesh_normalised(builder, observed))
    if (observed.side == "left") != (true_record.side == "left"):
        r = with_values(r, points_camera=mirror_points(r.points_camera),
                        vertices_camera=mirror_points(r.vertices_camera), faces=mirror_faces(np.asarray(r.faces)))
    return r


#: Per-sample results of an unfinished evaluation, one JSON line each after a header
#: line with the run's signature; a rerun with the same signature goes on from there.
PARTIAL_NAME = "samples.partial.jsonl"


def _loads(line: str):
    try:
        return json.loads(line)
    except json.JSONDecodeError:
        return None


def rows_still_valid(rows: list[dict], dataset, positions) -> list[dict]:
    """The leading ``rows`` of an interrupted run that are still the samples at ``positions``
    of ``dataset``: a split whose files changed since (a view frozen again while a render
    goes on can put other samples first) must not lend one sample's scores to another."""
    kept = []
    for row, i in zip(rows, positions):
        sid = dataset.sample_index(i)
        if sid is not None and int(row.get("index", -1)) != sid:
            break
        kept.append(row)
    return kept


class _Partial:
    """Append-only per-sample results (fsync'd line by line), so an interrupted
    evaluation loses at most the sample it was working on."""

    def __init__(self, path: Path, signature: dict):
        self.path, self.header = path, {"signature": signature}
        self._ready = False  # the file starts with our header

    def rows(self) -> list[dict]:
        """Rows kept from an interrupted run with the same signature (else none); a torn
        last line (killed mid-write) is dropped from the file."""
        if not self.path.is_file():
            return []
        lines = self.path.read_text().splitlines()
        if not lines or _loads(lines[0]) != self.header:
            return []
        rows = []
        for line in lines[1:]:
            row = _loads(line)
            if not isinstance(row, dict):
                self._rewrite(rows)
                break
            rows.append(row)
        self._ready = True
        return rows

    def _rewrite(self, rows: list[dict]) -> None:
        with atomic_path(self.path) as tmp:
            tmp.write_text("".join(json.dumps(r) + "\n" for r in [self.header, *rows]))
        self._ready = True

    def keep(self, rows: list[dict]) -> None:
        """Keep only ``rows`` (the leading ones still valid) in the file."""
        self._rewrite(rows)

    def append(self, row: dict) -> None:
        if not self._ready:  # no rows were kept: start the file afresh
            self._rewrite([])
        with open(self.path, "a") as fh:
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def remove(self) -> None:
        self.path.unlink(missing_ok=True)
