"""The open hand's on-disk cache gives the same hand and survives damage."""

import numpy as np

from ddfho.hand import open_template


def test_cache_round_trip_and_damaged_cache_is_rebuilt(tmp_path, monkeypatch, hand64):
    monkeypatch.setenv("DDFHO_CACHE_DIR", str(tmp_path))
    open_template._assets.cache_clear()
    try:
        built = open_template._assets()
        files = list(tmp_path.glob("open_hand-*.npz"))
        assert len(files) == 1
        open_template._assets.cache_clear()
        loaded = open_template._assets()
        for k in built:
            np.testing.assert_array_equal(built[k], loaded[k])
        np.testing.assert_array_equal(loaded["verts"], hand64.v_template.numpy())

        whole = files[0].read_bytes()
        for damaged in (b"not a cache", whole[: len(whole) // 2]):
            files[0].write_bytes(damaged)
            open_template._assets.cache_clear()
            rebuilt = open_template._assets()
            np.testing.assert_array_equal(rebuilt["faces"], built["faces"])
            with np.load(files[0]) as again:  # rewritten whole
                np.testing.assert_array_equal(again["verts"], built["verts"])
    finally:
        open_template._assets.cache_clear()
