"""Paired differences with bootstrap intervals (``ddfho.metrics.paired``): what
``bench/compare.py --baseline`` prints for "DDF-HO ahead of the SDF baseline"."""

import csv
import math

import numpy as np
import pytest

from ddfho.errors import DdfhoError
from ddfho.metrics.paired import paired_differences, paired_markdown, read_sample_rows


def _rows(f5, f10=None, cd=None, cats=None, start=0):
    n = len(f5)
    f10 = f5 if f10 is None else f10
    cd = [1.0] * n if cd is None else cd
    cats = ["can"] * n if cats is None else cats
    return [{"index": start + i, "category": cats[i], "f@5mm": f5[i], "f@10mm": f10[i], "cd_x1e4": cd[i]}
            for i in range(n)]


def test_a_method_better_on_every_sample_is_ahead_with_a_tight_interval():
    rng = np.random.default_rng(1)
    base = rng.uniform(0.2, 0.6, 50)
    cd = rng.uniform(2, 8, 50)
    res = paired_differences(_rows(list(base + 0.1), cd=list(cd - 1.0)), _rows(list(base), cd=list(cd)))
    f5, c = res["overall"]["f@5mm"], res["overall"]["cd_x1e4"]
    assert f5["difference"] == pytest.approx(0.1) and f5["low"] == pytest.approx(0.1) and f5["high"] == pytest.approx(0.1)
    assert f5["method_ahead"] and f5["method_better_share"] == 1.0
    assert c["difference"] == pytest.approx(-1.0) and c["method_ahead"]  # lower CD is better
    assert res["overall"]["count"] == 50


def test_equal_methods_are_not_ahead():
    rows = _rows([0.3, 0.4, 0.5, 0.6])
    res = paired_differences(rows, rows)
    for key in ("f@5mm", "f@10mm", "cd_x1e4"):
        m = res["overall"][key]
        assert m["difference"] == 0 and not m["method_ahead"] and m["method_better_share"] == 0


def test_interval_covers_the_true_mean_difference_and_is_reproducible():
    rng = np.random.default_rng(0)
    base = rng.uniform(0.2, 0.6, 400)
    d = rng.normal(0.05, 0.1, 400)
    a, b = _rows(list(base + d)), _rows(list(base))
    res = paired_differences(a, b, seed=3)
    m = res["overall"]["f@5mm"]
    assert m["low"] < d.mean() < m["high"] and m["low"] > 0  # ahead: the interval excludes 0
    half = 1.96 * d.std(ddof=1) / math.sqrt(len(d))  # the normal approximation's half width
    assert (m["high"] - m["low"]) / 2 == pytest.approx(half, rel=0.15)
    assert paired_differences(a, b, seed=3) == res


def test_per_category_pairs_and_unpaired_samples():
    a = _rows([0.5, 0.6, 0.7, 0.2], cats=["can", "can", "bowl", "bowl"])
    b = _rows([0.4, 0.5, 0.9], cats=["can", "can", "bowl"])  # sample 3 has no pair
    res = paired_differences(a, b)
    assert res["only_method"] == 1 and res["only_baseline"] == 0
    assert res["per_category"]["can"]["count"] == 2 and res["per_category"]["bowl"]["count"] == 1
    assert res["per_category"]["can"]["f@5mm"]["difference"] == pytest.approx(0.1)
    assert res["per_category"]["bowl"]["f@5mm"]["difference"] == pytest.approx(-0.2)
    table = paired_markdown("DDF-HO", "SDF", res)
    assert "| overall | 3 |" in table and "| bowl | 1 |" in table and "Unpaired samples left out: 1 of DDF-HO" in table


def test_a_sample_without_prediction_drops_out_of_cd_only():
    a = _rows([0.0, 0.5, 0.6], cd=[math.inf, 2.0, 3.0])
    b = _rows([0.3, 0.4, 0.5], cd=[4.0, 3.0, 4.0])
    m = paired_differences(a, b)["overall"]
    assert m["cd_x1e4"]["pairs"] == 2 and m["cd_x1e4"]["dropped"] == 1
    assert m["cd_x1e4"]["difference"] == pytest.approx(-1.0)
    assert m["f@5mm"]["pairs"] == 3 and m["f@5mm"]["difference"] == pytest.approx((-0.3 + 0.1 + 0.1) / 3)


def test_no_common_sample_is_a_clear_error():
    with pytest.raises(DdfhoError, match="share no sample"):
        paired_differences(_rows([0.5, 0.6]), _rows([0.5, 0.6], start=10))


def test_reads_the_samples_table_that_evaluate_writes(tmp_path):
    cols = ["index", "category", "points_f@5mm", "points_f@10mm", "points_cd_x1e4", "mesh_f@5mm", "mesh_f@10mm",
            "mesh_cd_x1e4", "mesh_normal_deg", "seconds"]
    with open(tmp_path / "samples.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, cols)
        w.writeheader()
        w.writerow(dict(zip(cols, [16, "bottle", 0.6, 0.8, 3.0, 0.5, 0.7, 4.0, "", 1.2])))
        w.writerow(dict(zip(cols, [17, "can", 0.4, 0.7, 5.0, 0.3, 0.6, "inf", "", 1.1])))
    mesh = read_sample_rows(tmp_path, "mesh")
    points = read_sample_rows(tmp_path / "samples.csv", "points")
    assert [r["index"] for r in mesh] == [16, 17] and mesh[0]["category"] == "bottle"
    assert mesh[0]["f@5mm"] == 0.5 and math.isinf(mesh[1]["cd_x1e4"]) and "normal_deg" not in mesh[0]
    assert points[1]["cd_x1e4"] == 5.0
    with pytest.raises(DdfhoError, match="no 'sdf_\\*' columns"):
        read_sample_rows(tmp_path, "sdf")
    with pytest.raises(DdfhoError, match="ddfho evaluate"):
        read_sample_rows(tmp_path / "missing", "mesh")
