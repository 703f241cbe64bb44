"""Ray files (.npz) and the object -> normalised frame helpers."""

import numpy as np
import pytest
import torch
import trimesh

from ddfho.ddf import (
    FORMAT_VERSION,
    RaySet,
    distances_to_metres,
    distances_to_normalised,
    generate_ground_truth,
    hand_to_normalised_matrix,
    load_rayset,
    object_to_normalised,
    query_rays,
    save_rayset,
)
from ddfho.errors import DdfhoError
from ddfho.geometry import hand_to_normalised, normalised_center


@pytest.fixture(scope="module")
def rays():
    m = trimesh.creation.box(extents=(0.3, 0.2, 0.4))
    return generate_ground_truth(m, np.random.default_rng(0), n=3000)


def _same(a: RaySet, b: RaySet):
    for name in ("origins", "dirs", "kind", "hit", "dist"):
        x, y = getattr(a, name), getattr(b, name)
        if x is None:
            assert y is None
        else:
            assert x.dtype == y.dtype and np.array_equal(x, y), name
    assert a.domain_radius == b.domain_radius


def test_round_trip(tmp_path, rays):
    p = save_rayset(tmp_path / "obj" / "rays.npz", rays)
    _same(rays, load_rayset(p))
    q = query_rays(np.random.default_rng(1), 100, domain_radius=0.7)
    save_rayset(tmp_path / "query.rays", q)  # any suffix: the file keeps its name
    back = load_rayset(tmp_path / "query.rays")
    _same(q, back)
    assert not back.has_gt
    assert sorted(x.name for x in tmp_path.rglob("*")) == ["obj", "query.rays", "rays.npz"]  # no temp files left


def test_bad_files(tmp_path, rays):
    with pytest.raises(DdfhoError, match="does not exist"):
        load_rayset(tmp_path / "nope.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DdfhoError, match="not a readable ray file"):
        load_rayset(tmp_path / "junk.npz")
    good = dict(np.load(save_rayset(tmp_path / "ok.npz", rays)))
    bad = dict(good, format_version=np.array(FORMAT_VERSION + 1))
    np.savez(tmp_path / "v2.npz", **bad)
    with pytest.raises(DdfhoError, match="version"):
        load_rayset(tmp_path / "v2.npz")
    missing = {k: v for k, v in good.items() if k != "dirs"}
    np.savez(tmp_path / "missing.npz", **missing)
    with pytest.raises(DdfhoError, match="missing dirs"):
        load_rayset(tmp_path / "missing.npz")
    no_dist = {k: v for k, v in good.items() if k != "dist"}
    np.savez(tmp_path / "nodist.npz", **no_dist)
    with pytest.raises(DdfhoError, match="lacks dist"):
        load_rayset(tmp_path / "nodist.npz")
    short = dict(good, hit=good["hit"][:-1])
    np.savez(tmp_path / "short.npz", **short)
    with pytest.raises(DdfhoError, match="short.npz"):
        load_rayset(tmp_path / "short.npz")
    with pytest.raises(DdfhoError, match="RaySet"):
        save_rayset(tmp_path / "x.npz", {"origins": 1})


def test_rayset_validation():
    with pytest.raises(DdfhoError, match="both hit and dist"):
        RaySet(np.zeros((2, 3)), np.ones((2, 3)), np.zeros(2), hit=np.ones(2, bool))
    with pytest.raises(DdfhoError, match="dirs"):
        RaySet(np.zeros((2, 3)), np.ones((3, 3)), np.zeros(2))
    r = RaySet(np.zeros((2, 3)), np.ones((2, 3)), np.zeros(2)).with_gt([True, False], [0.5, 7.0])
    assert r.dist.tolist() == [0.5, 0.0]  # misses store 0


def test_object_to_normalised():
    rng = np.random.default_rng(2)
    mcp = np.array([-0.09, 0.005, 0.02])
    obj = trimesh.creation.icosphere(2, radius=0.04)
    obj.apply_translation([-0.08, -0.06, 0.01])
    mesh_n, T = object_to_normalised(obj.vertices, obj.faces, mcp)
    c = mcp + np.array([0.0, -0.08, 0.0])
    np.testing.assert_allclose(mesh_n.vertices, (obj.vertices - c) / 0.2, atol=1e-12)
    ref = hand_to_normalised(torch.from_numpy(obj.vertices), normalised_center(torch.from_numpy(mcp))).numpy()
    np.testing.assert_allclose(mesh_n.vertices, ref, atol=1e-12)
    np.testing.assert_allclose(obj.vertices @ T[:3, :3].T + T[:3, 3], mesh_n.vertices, atol=1e-12)
    np.testing.assert_array_equal(mesh_n.faces, obj.faces)
    np.testing.assert_allclose(T, hand_to_normalised_matrix(mcp))
    mesh_t, _ = object_to_normalised(obj, index_mcp_hand=mcp)  # a trimesh works too
    np.testing.assert_allclose(mesh_t.vertices, mesh_n.vertices)
    # distances: a hit distance in normalised units is 0.2 x metres
    x = rng.uniform(0, 2, 10)
    np.testing.assert_allclose(distances_to_metres(x), 0.2 * x)
    np.testing.assert_allclose(distances_to_normalised(distances_to_metres(x)), x)
    # the radius is 0.04 m = 0.2 normalised
    assert np.linalg.norm(mesh_n.vertices - mesh_n.vertices.mean(0), axis=1).max() == pytest.approx(0.2, rel=1e-6)


def test_object_to_normalised_bad_input():
    box = trimesh.creation.box()
    with pytest.raises(DdfhoError, match="index_mcp_hand"):
        object_to_normalised(box.vertices, box.faces, [0, 0])
    with pytest.raises(DdfhoError, match="outside"):
        object_to_normalised(box.vertices, box.faces + 100, [0, 0, 0])
    with pytest.raises(DdfhoError, match="expected \\(V, 3\\)"):
        object_to_normalised(np.zeros((4, 2)), box.faces, [0, 0, 0])
    with pytest.raises(DdfhoError, match="required"):
        object_to_normalised(box, index_mcp_hand=None)
