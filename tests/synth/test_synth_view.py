"""A frozen view of a dataset being rendered: training beside `ddfho synth` sees fixed splits."""

import pytest

from ddfho.data.sample_format import read_json, read_split, sample_name, write_json, write_splits
from ddfho.data.synthetic import check_synthetic_layout
from ddfho.errors import DdfhoError
from ddfho.synth.view import freeze_view


def _fake_dataset(root, split_of):
    """The files a render leaves for finished samples (folders with a meta.json)."""
    write_json(root / "dataset.json", {"format": 2, "settings": {"seed": 0}})
    (root / "objects").mkdir(parents=True, exist_ok=True)
    for i in split_of:
        write_json(root / "samples" / sample_name(i) / "meta.json", {"index": i})
    write_splits(root, split_of)


def test_view_lists_the_finished_samples_and_links_to_the_same_files(tmp_path):
    data, view = tmp_path / "data", tmp_path / "data-v"
    _fake_dataset(data, {0: "train", 1: "val", 2: "train", 3: "test"})
    counts = freeze_view(data, view)
    assert counts == {"train": 2, "val": 1, "test": 1}
    check_synthetic_layout(view)
    assert read_split(view, "train") == [0, 2] and read_split(view, "test") == [3]
    assert read_json(view / "samples" / sample_name(2) / "meta.json") == {"index": 2}
    assert (view / "samples").is_symlink() and not (view / "samples").readlink().is_absolute()
    assert read_json(view / "dataset.json")["view_counts"] == counts
    # a cache written through the view lands in the dataset's cache
    (view / "cache" / "rays16").mkdir(parents=True)
    assert (data / "cache" / "rays16").is_dir()


def test_the_view_stays_frozen_until_frozen_again(tmp_path):
    data, view = tmp_path / "data", tmp_path / "data-v"
    _fake_dataset(data, {0: "train", 1: "val"})
    freeze_view(data, view)
    _fake_dataset(data, {0: "train", 1: "val", 4: "train", 5: "train"})  # the render went on
    assert read_split(view, "train") == [0]
    assert freeze_view(data, view)["train"] == 3
    assert read_split(view, "train") == [0, 4, 5]


def test_a_split_entry_without_its_folder_is_left_out(tmp_path):
    data, view = tmp_path / "data", tmp_path / "data-v"
    _fake_dataset(data, {0: "train", 1: "train"})
    write_splits(data, {0: "train", 1: "train", 7: "train"})  # 7's folder is not there
    assert freeze_view(data, view)["train"] == 2
    assert read_split(view, "train") == [0, 1]


def test_a_view_over_the_dataset_or_a_real_folder_is_refused(tmp_path):
    data = tmp_path / "data"
    _fake_dataset(data, {0: "train"})
    with pytest.raises(DdfhoError, match="is the dataset itself"):
        freeze_view(data, data)
    other = tmp_path / "other"
    (other / "samples").mkdir(parents=True)
    with pytest.raises(DdfhoError, match="not a view"):
        freeze_view(data, other)
    with pytest.raises(DdfhoError, match="not a ddfho synth dataset"):
        freeze_view(tmp_path / "missing", tmp_path / "v")
