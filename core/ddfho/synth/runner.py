"""Run ``ddfho synth``: shards, worker processes, progress, resume, split files.

Sample k is made only from (settings, k), so any set of machines and processes can
render disjoint shards into one folder; finished samples are skipped, failures are
recorded in ``DIR/failures/<id>.json`` and not retried by later runs.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import re
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ddfho.data.sample_format import (finished_samples, read_json, remove_stale_temporaries, sample_name,
                                      write_json, write_splits)
from ddfho.errors import DdfhoError
from ddfho.stop_signals import StopRequest
from ddfho.synth.settings import SynthSettings, open_dataset

log = logging.getLogger(__name__)


@dataclass
class SynthReport:
    """What a run did.  ``objects``: user mesh file -> {"status": "kept" | "rebuilt" |
    "refused", "reason"} for the objects this run loaded (a refused object's samples
    are in ``failed`` too, all with its one reason)."""

    requested: int
    already_done: int
    made: list[int] = field(default_factory=list)
    failed: dict[int, str] = field(default_factory=dict)
    seconds: float = 0.0
    objects: dict[str, dict] = field(default_factory=dict)
    stopped_by: str | None = None  # "SIGTERM" / "SIGINT" when a signal ended the run early

    @property
    def seconds_per_sample(self) -> float:
        return self.seconds / max(1, len(self.made))

    @property
    def rebuilt(self) -> dict[str, str]:
        """file -> why it was rebuilt closed."""
        return {f: o["reason"] for f, o in self.objects.items() if o["status"] == "rebuilt"}

    @property
    def refused(self) -> dict[str, str]:
        """file -> why it cannot be used (what to fix)."""
        return {f: o["reason"] for f, o in self.objects.items() if o["status"] == "refused"}

    def object_lines(self, shown: int = 10) -> list[str]:
        """The end-of-run lines about user meshes (none for procedural objects): counts,
        each refused file once with its reason, then the other failed samples."""
        if not self.objects:
            lines = []
        else:
            rebuilt = self.rebuilt
            kinds = sorted(set(rebuilt.values()))
            lines = [f"objects: {len(self.objects)} used, {len(rebuilt)} rebuilt watertight"
                     + (f" ({', '.join(kinds)})" if kinds else "") + f", {len(self.refused)} refused"]
            lines += [f"  refused {f}: {reason}" for f, reason in sorted(self.refused.items())[:shown]]
        refused_reasons = set(self.refused.values())
        other = [(i, e) for i, e in sorted(self.failed.items()) if e not in refused_reasons]
        lines += [f"  sample {i}: {e}" for i, e in other[:5]]
        return lines


def parse_shard(text: str | None) -> tuple[int, int]:
    if not text:
        return 0, 1
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise DdfhoError(f"--shard takes i/n (e.g. 0/4), got {text!r}") from None
    if n < 1 or not 0 <= i < n:
        raise DdfhoError(f"--shard {text}: need 0 <= i < n")
    return i, n


def _failure_path(root: Path, index: int) -> Path:
    return Path(root) / "failures" / f"{sample_name(index)}.json"


_WORKER = None


_BLENDER_SCRIPT_PATH = re.compile(r"[\\/]bpy[\\/]\d+\.\d+[\\/]scripts")


def _init_worker(root: str, settings: dict, device: str, threads: int) -> None:
    global _WORKER
    # A parent that has imported bpy passes Blender's script folders on sys.path to
    # spawned children, where bpy/<version>/scripts/modules/bpy would shadow bpy itself.
    sys.path[:] = [p for p in sys.path if not _BLENDER_SCRIPT_PATH.search(p)]
    import torch

    from ddfho.synth.sample import SampleMaker

    from ddfho.render.cycles import set_render_threads

    torch.set_num_threads(threads)
    set_render_threads(threads)  # Cycles too: N workers share the cores instead of each taking all
    s = dict(settings)
    s["categories"] = tuple(s["categories"])
    _WORKER = SampleMaker(Path(root), SynthSettings(**s), device=device)


def _init_pool_worker(*args) -> None:
    """A pool worker's start: Ctrl-C reaches the whole process group, and the main
    process alone handles it (it ends the pool), so a worker ignores SIGINT and prints
    no traceback of its own.  SIGTERM keeps its default: it is how the pool ends them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _init_worker(*args)


def _render_in_pool(todo: list[int], root: Path, settings: SynthSettings, device: str, workers: int,
                    stop: StopRequest, record) -> None:
    """Render ``todo`` in ``workers`` spawned processes, one object's samples to a
    worker, handing each result to ``record``; returns early once ``stop`` is asked
    (leaving the ``with`` terminates the workers and their samples in progress)."""
    ctx = mp.get_context("spawn")
    threads = max(1, (mp.cpu_count() or 1) // workers)
    with ctx.Pool(workers, initializer=_init_pool_worker,
                  initargs=(str(root), settings.to_dict(), device, threads)) as pool:
        results = pool.imap_unordered(_work_group, group_by_object(todo, settings))
        while True:
            try:  # a timeout, so that a signal is acted on within a second, not after a group
                group = results.next(timeout=STOP_POLL_SECONDS if stop.signal is None else 0)
            except mp.TimeoutError:
                if stop.signal is not None:  # the groups finished before the stop are recorded
                    return
                continue
            except StopIteration:
                return
            for result in group:  # all written already, so all recorded
                record(*result)


#: How often (seconds) the pool loop looks whether a stop was asked while it waits.
STOP_POLL_SECONDS = 0.5


def _work(index: int) -> tuple[int, str | None, dict | None]:
    """(index, error or None, what happened to its user mesh or None)."""
    from ddfho.synth.sample import SampleFailed

    try:
        _WORKER.write(index)
        error = None
    except FileExistsError:  # another shard finished it meanwhile
        error = None
    except SampleFailed as exc:  # this sample only; configuration errors stop the run
        error = str(exc)
    return index, error, _WORKER.outcome(index)


def _work_group(indices: list[int]) -> list[tuple[int, str | None, dict | None]]:
    return [_work(k) for k in indices]


def group_by_object(todo: list[int], settings: SynthSettings) -> list[list[int]]:
    """``todo`` in runs of samples that share an object, so one worker builds each
    object (and its SDF) once instead of every worker building it again."""
    groups: dict[int, list[int]] = {}
    for k in todo:
        groups.setdefault(k // settings.grasps_per_object, []).append(k)
    return list(groups.values())


#: Finished samples between rewrites of the split files while rendering, so training or
#: ``ddfho rays`` can start on the part already rendered (the last rewrite is at the end).
SPLITS_REFRESH_EVERY = 50


def run_synth(root: Path, settings: SynthSettings, num: int, shard: tuple[int, int] = (0, 1), workers: int = 1,
              device: str = "auto", progress: bool = True, split: str | None = None, first: int = 0) -> SynthReport:
    """Render samples ``first..num-1`` of this shard into ``root`` (resuming); with
    ``split``, only those the plan puts in that split (each sample is a pure function of
    the settings and its index, so these are the very samples of the full dataset).
    ``first`` renders a later part of the dataset before the earlier one (the earlier
    part follows when rerun with ``first=0``)."""
    if num < 1:
        raise DdfhoError("--num must be at least 1")
    if not 0 <= first < num:
        raise DdfhoError(f"--first {first}: need 0 <= first < --num ({num})")
    if workers < 1:
        raise DdfhoError("--workers must be at least 1")
    if split is not None and split not in ("train", "val", "test"):
        raise DdfhoError(f"--split {split}: choose train, val or test")
    check_inputs(settings)
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    open_dataset(root, settings)
    if shard == (0, 1):
        remove_stale_temporaries(root)  # other shards may be writing when sharded
    done = finished_samples(root)
    in_split = split_of_sample(settings)
    wanted = [k for k in range(shard[0], num, shard[1]) if k >= first and (split is None or in_split(k) == split)]
    todo = [k for k in wanted if k not in done and not _failure_path(root, k).exists()]
    report = SynthReport(requested=len(wanted), already_done=len(wanted) - len(todo))
    start = time.perf_counter()
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="sample", desc="ddfho synth", dynamic_ncols=True)

    def record(index: int, error: str | None, outcome: dict | None = None) -> None:
        refused = outcome is not None and outcome["status"] == "refused"
        if outcome is not None and outcome["file"] not in report.objects:
            report.objects[outcome["file"]] = {"status": outcome["status"], "reason": outcome["reason"]}
            if refused:  # once per object, not once per sample
                log.warning("object %s refused: %s", outcome["file"], outcome["reason"])
        if error is None:
            report.made.append(index)
            if len(report.made) % SPLITS_REFRESH_EVERY == 0:
                refresh_splits(root, settings)  # a render still running is already a usable dataset
        else:
            report.failed[index] = error
            write_json(_failure_path(root, index), {"index": index, "error": error})
            if not refused:
                log.warning("sample %d failed: %s", index, error)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(failed=len(report.failed))

    # A signal ends the run between samples (one process) or at once (worker pool, whose
    # samples in progress are dropped whole: each is written atomically, so the rerun
    # that resumes makes them again and loses nothing).
    stop = StopRequest("stopping the render; rerun the same command to resume")
    try:
        with stop:
            if workers == 1 or len(todo) <= 1:
                import torch

                _init_worker(str(root), settings.to_dict(), device, threads=torch.get_num_threads())
                for k in todo:
                    if stop.signal is not None:
                        break
                    record(*_work(k))
            else:
                _render_in_pool(todo, root, settings, device, workers, stop, record)
    finally:
        report.stopped_by = stop.signal
        if bar is not None:
            bar.close()
        report.seconds = time.perf_counter() - start
        refresh_splits(root, settings)
    return report


def check_inputs(settings: SynthSettings) -> None:
    """Fail before rendering anything when an input folder is unusable."""
    if settings.backgrounds_dir:
        from ddfho.render.appearance import list_background_images

        if not list_background_images(settings.backgrounds_dir):
            raise DdfhoError(f"--backgrounds {settings.backgrounds_dir} holds no readable images; add .png/.jpg "
                             "images or leave the option out for procedural backgrounds")
    if settings.objects_dir:
        from ddfho.shapes import scan_objects

        scan_objects(settings.objects_dir)  # raises on a missing or empty folder


def split_of_sample(settings: SynthSettings):
    """index -> "train" | "val" | "test", as the plan assigns it (by object instance)."""
    from ddfho.synth.plan import plan_sample

    n_files = None
    if settings.objects_dir:
        from ddfho.shapes import scan_objects

        n_files = len(scan_objects(settings.objects_dir))
    return lambda k: plan_sample(k, settings.grasps_per_object, len(settings.categories), n_files).split


def refresh_splits(root: Path, settings: SynthSettings) -> dict[str, int]:
    """Rewrite the split files from the samples present; returns the count per split."""
    split = split_of_sample(settings)
    split_of = {k: split(k) for k in finished_samples(root)}
    write_splits(root, split_of)
    counts = {s: sum(1 for v in split_of.values() if v == s) for s in ("train", "val", "test")}
    return counts


def dataset_summary(root: Path) -> dict:
    """Counts of finished samples and failures (for `ddfho synth` output)."""
    failures = list((Path(root) / "failures").glob("*.json"))
    return {"samples": len(finished_samples(root)), "failures": len(failures),
            "settings": read_json(Path(root) / "dataset.json").get("settings")}
