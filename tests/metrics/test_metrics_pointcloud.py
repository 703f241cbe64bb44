"""Hand-computed cases for the IHOI point metrics (CD in m^2, textbook F-score)."""

import math

import numpy as np
import pytest
import trimesh

from ddfho.errors import DdfhoError
from ddfho.metrics import chamfer_distance, evaluate_points, fscore, sample_surface


def grid(spacing=0.03, n=5):
    """A sparse grid: every point's nearest neighbour is ``spacing`` (> 2 cm) away."""
    a = np.arange(n) * spacing
    return np.stack(np.meshgrid(a, a, a, indexing="ij"), -1).reshape(-1, 3)


def test_identical_clouds():
    g = grid()
    r = evaluate_points(g, g)
    assert r["cd"] == 0.0 and r["cd_x1e4"] == 0.0
    assert r["f@5mm"] == r["f@10mm"] == 1.0
    assert r["precision@5mm"] == r["recall@5mm"] == 1.0
    assert all(isinstance(v, (float, int)) for v in r.values())


def test_3mm_shift_scores_one_at_both_thresholds():
    g = grid()
    r = evaluate_points(g + [0.003, 0, 0], g)
    assert r["f@5mm"] == 1.0 and r["f@10mm"] == 1.0
    assert r["cd"] == pytest.approx(2 * 0.003**2)
    assert r["cd_x1e4"] == pytest.approx(0.18)


def test_7mm_shift_fails_5mm_passes_10mm():
    g = grid()
    p = g + [0.0, 0.007, 0.0]
    assert fscore(p, g, 0.005) == (0.0, 0.0, 0.0)
    assert fscore(p, g, 0.01) == (1.0, 1.0, 1.0)
    assert chamfer_distance(p, g) == pytest.approx(2 * 0.007**2)


def test_half_coverage_precision_one_recall_half_textbook():
    g = grid(n=4)  # 64 points
    p = g[g[:, 0] < 0.04]  # the half with x in {0, 0.03}: 32 points, exact subset
    f, prec, rec = fscore(p, g, 0.005)
    assert prec == 1.0  # every predicted point is on GT
    assert rec == 0.5  # half the GT is covered
    assert f == pytest.approx(2 * 1 * 0.5 / 1.5)
    # The reference code's bug (precision divided by the GT count) would give 0.5 here.
    assert prec != len(p) / len(g)
    # And the converse: a prediction with extra points has recall 1, precision < 1.
    f2, prec2, rec2 = fscore(g, p, 0.005)
    assert (prec2, rec2) == (0.5, 1.0)


def test_chamfer_two_point_example_by_hand():
    pred = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]])
    gt = np.array([[0.0, 0.002, 0.0]])
    # pred -> gt: d^2 = 0.002^2 and 0.01^2 + 0.002^2; mean = (4e-6 + 1.04e-4) / 2 = 5.4e-5
    # gt -> pred: nearest is the origin, d^2 = 4e-6
    assert chamfer_distance(pred, gt) == pytest.approx(5.4e-5 + 4e-6)
    assert evaluate_points(pred, gt)["cd_x1e4"] == pytest.approx(0.58)
    f, p, r = fscore(pred, gt, 0.005)
    assert (p, r) == (0.5, 1.0)


def test_empty_prediction_scores_zero_and_infinite_cd():
    g = grid()
    r = evaluate_points(np.zeros((0, 3)), g)
    assert r["f@5mm"] == r["f@10mm"] == 0.0 and r["recall@5mm"] == 0.0
    assert math.isinf(r["cd"]) and math.isinf(r["cd_x1e4"])
    assert math.isinf(chamfer_distance([], g))


def test_bad_inputs_raise_one_line_errors():
    g = grid()
    with pytest.raises(DdfhoError, match="empty"):
        evaluate_points(g, np.zeros((0, 3)))
    with pytest.raises(DdfhoError, match=r"\(N, 3\)"):
        chamfer_distance(np.zeros((4, 2)), g)
    with pytest.raises(DdfhoError, match="non-finite"):
        chamfer_distance(np.full((2, 3), np.nan), g)
    with pytest.raises(DdfhoError, match="tau"):
        fscore(g, g, 0.0)


def test_custom_taus_and_torch_input():
    import torch
    g = grid()
    r = evaluate_points(torch.as_tensor(g + [0.002, 0, 0]), g, taus=(0.001, 0.0025))
    assert r["f@1mm"] == 0.0 and r["f@2.5mm"] == 1.0


def test_sample_surface_is_seeded_and_on_the_surface():
    sph = trimesh.creation.icosphere(4, radius=0.04)
    a = sample_surface(sph, n=12000, seed=3)
    b = sample_surface(sph.vertices, sph.faces, n=12000, seed=3)
    assert a.shape == (12000, 3) and np.array_equal(a, b)
    assert not np.array_equal(a, sample_surface(sph, n=12000, seed=4))
    assert np.allclose(np.linalg.norm(a, axis=1), 0.04, atol=2e-4)
    with pytest.raises(DdfhoError, match="faces"):
        sample_surface(sph.vertices)
