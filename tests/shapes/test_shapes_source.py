"""ObjectSource: deterministic objects by (index, seed), procedural or from a folder."""

import numpy as np
import pytest
import trimesh

from ddfho.errors import DdfhoError
from ddfho.shapes import CATEGORIES, ObjectSource


def test_procedural_is_deterministic_per_seed_and_index():
    source = ObjectSource.procedural()
    assert source.is_procedural and source.categories == CATEGORIES and len(source) == 8
    a, b = source.get(10, seed=3), source.get(10, seed=3)
    assert a.category == CATEGORIES[10 % 8]
    assert a.vertices.tobytes() == b.vertices.tobytes() and a.faces.tobytes() == b.faces.tobytes()
    assert a.instance_id == "camera-s3-i10"
    c = source.get(2, seed=3)  # same category, other index: another instance
    assert c.category == a.category and not np.array_equal(c.extents, a.extents)
    d = source.get(10, seed=4)
    assert not np.array_equal(d.extents, a.extents)
    assert source.valid_indices() == list(range(8))


def test_procedural_subset_follows_the_category_order():
    source = ObjectSource(["knife", "remote_control", "bottle", "knife"])
    assert source.categories == ("bottle", "knife", "remote")
    assert [source.get(i, 0).category for i in (0, 1, 2, 3)] == ["bottle", "knife", "remote", "bottle"]
    assert ObjectSource("can").categories == ("can",)


def _folder(tmp_path):
    (tmp_path / "can").mkdir()
    box = trimesh.creation.box([1.0, 0.8, 2.0])  # unit-scaled: rescaled on load
    box.export(tmp_path / "can" / "a.obj")
    trimesh.creation.icosphere(2, radius=0.04).export(tmp_path / "b.ply")  # metres: kept
    (tmp_path / "c.stl").write_bytes(b"\x13\x37" * 300)  # unreadable
    return tmp_path


def test_folder_source(tmp_path):
    source = ObjectSource.from_directory(_folder(tmp_path))
    assert not source.is_procedural and len(source) == 3
    assert [p.name for p in source.files] == ["b.ply", "c.stl", "a.obj"]  # sorted by relative path: b, c, can/a
    a1, a2 = source.get(2, seed=1), source.get(5, seed=1)
    assert a1.category == "can" and a1.source.endswith("a.obj") and a1.instance_id == "can-a"
    assert source.get(2, seed=1).vertices.tobytes() == a1.vertices.tobytes()
    assert not np.array_equal(a1.extents, a2.extents)  # other (seed, index): other drawn size
    sphere = source.get(0, seed=0)
    np.testing.assert_allclose(sphere.extents.max(), 0.08, rtol=1e-3)
    with pytest.raises(DdfhoError, match="c.stl"):
        source.get(1, seed=0)
    assert source.valid_indices() == [0, 2]


def test_folder_source_with_category(tmp_path):
    source = ObjectSource(directory=_folder(tmp_path), category="remote control")
    assert source.get(0, 0).category == "remote"


def test_bad_arguments(tmp_path):
    with pytest.raises(DdfhoError, match="not both"):
        ObjectSource(["can"], directory=tmp_path)
    with pytest.raises(DdfhoError, match="holds no meshes"):
        ObjectSource(directory=tmp_path)
    with pytest.raises(DdfhoError, match="at least one"):
        ObjectSource([])
    with pytest.raises(DdfhoError, match="unknown object category"):
        ObjectSource(["mug"])
    source = ObjectSource(["can"])
    with pytest.raises(DdfhoError, match="index"):
        source.get(-1, 0)
    with pytest.raises(DdfhoError, match="seed"):
        source.get(0, 1.5)
