"""Geodesic distances along the skeleton tree vs networkx shortest paths."""

import networkx as nx
import pytest
import torch

from ddfho.errors import DdfhoError
from ddfho.geometry import (
    bone_lengths,
    closest_bone,
    joint_geodesic_matrix,
    nearest_joints_geodesic,
    normalize,
    point_to_joint_geodesic,
)
from ddfho.hand.skeleton import BONES, EXTENDED_PARENTS

D = torch.float64


def _graph(joints):
    g = nx.Graph()
    for a, b in BONES:
        g.add_edge(a, b, weight=float((joints[a] - joints[b]).norm()))
    return g


def _graph_with_point(joints, bone, u):
    """The skeleton graph with a query node 'q' splitting bone (a, b) at fraction u."""
    g = _graph(joints)
    a, b = BONES[bone]
    L = g[a][b]["weight"]
    g.remove_edge(a, b)
    g.add_edge(a, "q", weight=u * L)
    g.add_edge("q", b, weight=(1 - u) * L)
    return nx.single_source_dijkstra_path_length(g, "q")


def test_joint_matrix_matches_networkx():
    gen = torch.Generator().manual_seed(0)
    joints = torch.randn(3, 21, 3, generator=gen, dtype=D) * 0.05
    Dm = joint_geodesic_matrix(joints)
    assert Dm.shape == (3, 21, 21)
    for i in range(3):
        ref = dict(nx.all_pairs_dijkstra_path_length(_graph(joints[i])))
        expected = torch.tensor([[ref[a][b] for b in range(21)] for a in range(21)], dtype=D)
        assert torch.allclose(Dm[i], expected, atol=1e-12)
    assert torch.allclose(Dm, Dm.transpose(-1, -2)) and torch.all(Dm.diagonal(dim1=-2, dim2=-1) == 0)
    assert torch.allclose(bone_lengths(joints[0]), torch.tensor([_graph(joints[0])[a][b]["weight"] for a, b in BONES], dtype=D))


def test_point_to_joint_geodesic_matches_networkx():
    gen = torch.Generator().manual_seed(1)
    B, R = 2, 25
    joints = torch.randn(B, 21, 3, generator=gen, dtype=D) * 0.05
    bone = torch.randint(0, len(BONES), (B, R), generator=gen)
    u = torch.rand(B, R, generator=gen, dtype=D)
    u[:, 0], u[:, 1] = 0.0, 1.0  # at the joints themselves
    dist = point_to_joint_geodesic(bone, u, joints)
    assert dist.shape == (B, R, 21)
    for i in range(B):
        for r in range(R):
            ref = _graph_with_point(joints[i], int(bone[i, r]), float(u[i, r]))
            expected = torch.tensor([ref[n] for n in range(21)], dtype=D)
            assert torch.allclose(dist[i, r], expected, atol=1e-12)
    # shared joints (21, 3) broadcast against per-sample queries
    d0 = point_to_joint_geodesic(bone, u, joints[0])
    assert torch.allclose(d0[0], dist[0])


def test_nearest_joints_matches_brute_force_sort():
    gen = torch.Generator().manual_seed(2)
    joints = torch.randn(21, 3, generator=gen, dtype=D) * 0.05
    bone = torch.randint(0, len(BONES), (40,), generator=gen)
    u = torch.rand(40, generator=gen, dtype=D)
    idx, dist = nearest_joints_geodesic(bone, u, joints, k=8)
    assert idx.shape == (40, 8) and dist.shape == (40, 8) and idx.dtype == torch.long
    for r in range(40):
        ref = _graph_with_point(joints, int(bone[r]), float(u[r]))
        order = sorted(range(16), key=lambda n: ref[n])[:8]
        assert idx[r].tolist() == order
        assert torch.allclose(dist[r], torch.tensor([ref[n] for n in order], dtype=D), atol=1e-12)
    assert (idx < 16).all()
    # other candidate sets (e.g. all 21 extended joints)
    idx21, _ = nearest_joints_geodesic(bone, u, joints, k=3, candidate_joints=range(21))
    ref = _graph_with_point(joints, int(bone[0]), float(u[0]))
    assert idx21[0].tolist() == sorted(range(21), key=lambda n: ref[n])[:3]


def test_pipeline_closest_bone_to_nearest_joints_and_gradients():
    gen = torch.Generator().manual_seed(3)
    joints = (torch.randn(2, 21, 3, generator=gen, dtype=D) * 0.05).requires_grad_(True)
    o = torch.randn(2, 30, 3, generator=gen, dtype=D) * 0.1
    d = normalize(torch.randn(2, 30, 3, generator=gen, dtype=D))
    cb = closest_bone(o, d, joints)
    idx, dist = nearest_joints_geodesic(cb.bone, cb.u, joints)
    assert idx.shape == (2, 30, 8)
    (dist.sum() + cb.p_skel.sum()).backward()
    assert torch.isfinite(joints.grad).all()


def test_bad_inputs():
    joints = torch.zeros(16, 3, dtype=D)
    with pytest.raises(DdfhoError, match="21"):
        point_to_joint_geodesic(torch.zeros(3, dtype=torch.long), torch.zeros(3, dtype=D), joints)
    with pytest.raises(DdfhoError, match="k = 20"):
        nearest_joints_geodesic(torch.zeros(3, dtype=torch.long), torch.zeros(3, dtype=D), torch.zeros(21, 3), k=20)
    with pytest.raises(DdfhoError, match="not an edge"):
        point_to_joint_geodesic(torch.zeros(1, dtype=torch.long), torch.zeros(1), torch.zeros(21, 3), bones=[(1, 5)])
    assert len(EXTENDED_PARENTS) == 21
