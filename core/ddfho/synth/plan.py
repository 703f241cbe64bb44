"""Which object, split and random streams each sample index gets.

All of it is a pure function of (settings, sample index), so sharding, worker count
and restarts never change a sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Split of an object instance by its ordinal within its category: 8 train, 1 val,
#: 1 test in every 10, starting with train so that tiny datasets still train.
SPLIT_PATTERN = ("train", "test", "train", "val", "train", "train", "train", "train", "train", "train")


@dataclass(frozen=True)
class SamplePlan:
    index: int
    object_index: int  # which object of the source (shared by grasps_per_object samples)
    grasp_index: int  # which grasp of that object
    split: str


def plan_sample(index: int, grasps_per_object: int, n_categories: int, n_files: int | None = None) -> SamplePlan:
    """Procedural objects cycle through the categories; user folders through their files
    (``n_files``), so a file keeps one split however often it is reused."""
    obj = index // grasps_per_object
    ordinal = obj % n_files if n_files else obj // n_categories  # instance number within its kind
    return SamplePlan(index, obj, index % grasps_per_object, SPLIT_PATTERN[ordinal % len(SPLIT_PATTERN)])


def sample_rng(seed: int, index: int, stream: str) -> np.random.Generator:
    """Independent random stream ``stream`` of sample ``index``."""
    streams = {"grasp": 1, "placement": 2, "appearance": 3, "rays": 4}
    return np.random.default_rng(np.random.SeedSequence([seed, index, streams[stream]]))
