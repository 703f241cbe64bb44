"""Training reads a sample's rays through an uncompressed float16 copy
(``ddfho.ddf.storage.compact_rays_of``) or from ``rays.npz`` itself: both formats read,
the same rays to float16 precision, the copy renewed when the source changes."""

import os
import shutil

import numpy as np
import pytest
import torch

from ddfho.ddf.storage import compact_rays_of


def _write_rays(path, rng, n=500, shift=0.0):
    d = rng.normal(size=(n, 3))
    arrays = {"origins": rng.uniform(-1, 1, (n, 3)).astype(np.float32),
              "dirs": (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32),
              "kind": rng.integers(0, 4, n).astype(np.uint8), "hit": rng.random(n) < 0.5,
              "dist": (rng.uniform(0, 2, n) + shift).astype(np.float32)}
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return arrays


def test_compact_copy_reads_back_the_rays_to_float16_precision(tmp_path):
    src = tmp_path / "rays.npz"
    full = _write_rays(src, np.random.default_rng(0))
    copy = tmp_path / "cache" / "rays16" / "0000000.npz"
    first = compact_rays_of(src, copy)
    assert copy.is_file() and copy.stat().st_size < 0.8 * full["origins"].nbytes * 3
    again = compact_rays_of(src, copy)  # now from the copy
    without = compact_rays_of(src, None)  # no copy at all: the same values
    for k, v in full.items():
        for other in (first, again, without):
            assert other[k].dtype == (np.float32 if v.dtype == np.float32 else v.dtype)
            if v.dtype == np.float32:
                assert np.abs(other[k] - v).max() <= 2e-3, k
            else:
                assert np.array_equal(other[k], v), k
        assert np.array_equal(first[k], again[k]) and np.array_equal(first[k], without[k]), k
    np.testing.assert_allclose(np.linalg.norm(first["dirs"], axis=1), 1.0, atol=1e-6)


def test_compact_copy_is_renewed_when_the_source_changes(tmp_path):
    src, copy = tmp_path / "rays.npz", tmp_path / "copy.npz"
    _write_rays(src, np.random.default_rng(0))
    before = compact_rays_of(src, copy)["dist"]
    new = _write_rays(src, np.random.default_rng(0), shift=1.0)  # e.g. `ddfho rays` rewrote it
    os.utime(src, ns=(src.stat().st_atime_ns, src.stat().st_mtime_ns + 10**9))
    after = compact_rays_of(src, copy)["dist"]
    assert np.abs(after - new["dist"]).max() <= 4e-3 and np.abs(after - before).min() > 0.9
    copy.write_bytes(b"not a zip")  # a damaged copy is rewritten, not an error
    assert np.array_equal(compact_rays_of(src, copy)["dist"], after)


@pytest.mark.bpy  # the train_data fixture renders with Blender
def test_training_items_from_either_format(train_data, test_cfg, tmp_path):
    from ddfho.data.synthetic import SyntheticDataset

    root = tmp_path / "ds"
    shutil.copytree(train_data, root)
    fast = SyntheticDataset(root, "train", test_cfg, train=True, compact_rays=True)
    slow = SyntheticDataset(root, "train", test_cfg, train=True, compact_rays=False)
    assert len(fast) == len(slow) > 0
    for i in range(len(fast)):
        a, b = fast[i], slow[i]
        assert a.keys() == b.keys()
        for k in a:
            if k.startswith(("rays_o", "rays_d", "rays_dist", "sym_a_o", "sym_a_d", "sym_b_o", "sym_b_d")):
                assert (a[k] - b[k]).abs().max() <= 4e-3, k
            else:
                assert torch.equal(a[k], b[k]), k
        assert torch.equal(fast[i]["rays_o"], a["rays_o"])  # the second read, from the copy, is the same
    assert len(list((root / "cache" / "rays16").glob("*.npz"))) == len(fast)
