"""Graph arrays and mission geometry against their definitions (eqs. 9-11)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import ring_with_chords
from swarmftc.mission import (
    centroid_table,
    formation_offsets,
    jacobian,
    positions_from_tasks,
    task_functions,
)
from swarmftc.scenario import CircleCentroid, OffsetsFormation, PolygonFormation, WaypointCentroid
from swarmftc.topology import Topology


def test_laplacian_and_csr_follow_edges():
    topo = Topology((10, 20, 30), ((10, 20), (20, 30), (30, 10), (10, 30)))
    lap = topo.laplacian()
    # robot 30 hears 20 and 10; robot 20 hears 10; robot 10 hears 30
    assert lap.tolist() == [[1, 0, -1], [-1, 1, 0], [-1, -1, 2]]
    ptr, idx = topo.in_neighbours_csr()
    assert [idx[ptr[p]:ptr[p + 1]].tolist() for p in range(3)] == [[2], [0], [0, 1]]
    assert topo.in_neighbour_ids(30) == (10, 20)
    np.testing.assert_array_equal(lap.sum(axis=1), 0)


def test_strong_connectivity_and_survivability():
    ring = Topology((1, 2, 3, 4), ((1, 2), (2, 3), (3, 4), (4, 1)))
    assert ring.is_strongly_connected()
    assert ring.splitting_exclusions() == (1, 2, 3, 4)
    chords = Topology((1, 2, 3, 4, 5), tuple(map(tuple, ring_with_chords([1, 2, 3, 4, 5]))))
    assert chords.splitting_exclusions() == ()
    line = Topology((1, 2, 3), ((1, 2), (2, 3)))
    assert not line.is_strongly_connected()
    assert (2, 1) in line.unreachable_pairs()


def test_live_subgraph_laplacian():
    topo = Topology((1, 2, 3, 4, 5), tuple(map(tuple, ring_with_chords([1, 2, 3, 4, 5]))))
    live = np.array([True, False, True, True, True])
    lap = topo.laplacian(live)
    assert lap.shape == (4, 4)
    # robot 3 heard 1 and 2; without 2 it hears only 1
    assert lap[1].tolist() == [-1, 1, 0, 0]


@pytest.mark.parametrize("m,n", [(2, 2), (5, 2), (7, 3)])
def test_positions_from_tasks_is_inverse_jacobian(m, n, rng):
    sigma = rng.normal(size=m * n)
    dense = np.linalg.solve(jacobian(m, n), sigma)
    fast = positions_from_tasks(sigma[:n], sigma[n:].reshape(m - 1, n))
    np.testing.assert_allclose(fast.ravel(), dense, atol=1e-12)
    s1, s2 = task_functions(fast)
    np.testing.assert_allclose(np.concatenate([s1, s2.ravel()]), sigma, atol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_polygon_is_regular_and_replans_in_cyclic_order(dim):
    spec = PolygonFormation(kind="polygon", radius=0.3)
    live = np.ones(5, bool)
    off = formation_offsets(spec, live, dim)
    np.testing.assert_allclose(off.mean(axis=0), 0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(off, axis=1), 0.3)
    side = np.linalg.norm(np.diff(np.vstack([off, off[:1]]), axis=0), axis=1)
    np.testing.assert_allclose(side, 2 * 0.3 * np.sin(np.pi / 5))
    live[1] = False
    off4 = formation_offsets(spec, live, dim)
    np.testing.assert_allclose(off4[1], 0)
    sq = off4[live]
    np.testing.assert_allclose(np.linalg.norm(sq, axis=1), 0.3)
    ang = np.unwrap(np.arctan2(sq[:, 1], sq[:, 0]))
    np.testing.assert_allclose(np.diff(ang), np.pi / 2)  # a square, same cyclic order


def test_offsets_formation_keeps_points_centred():
    pts = [[0, 0], [1, 0], [1, 1], [0, 1]]
    spec = OffsetsFormation(kind="offsets", points=pts)
    off = formation_offsets(spec, np.array([True, True, False, True]), 2)
    np.testing.assert_allclose(off[[0, 1, 3]].mean(axis=0), 0, atol=1e-15)
    np.testing.assert_allclose(off[1] - off[0], [1, 0])


def test_centroid_rates_are_derivatives():
    t = np.linspace(0, 20, 20001)
    for spec in [CircleCentroid(kind="circle", center=[1.0, 2.0], radius=0.7, period=9.0),
                 WaypointCentroid(kind="waypoints", times=[0.0, 4.0, 12.0],
                                  points=[[0.0, 0.0], [2.0, 1.0], [2.0, -3.0]])]:
        c, cd = centroid_table(spec, t, 2)
        num = np.gradient(c, t, axis=0)
        inner = np.all(np.abs(t[:, None] - np.array([0.0, 4.0, 12.0])) > 0.01, axis=1)
        np.testing.assert_allclose(cd[inner], num[inner], atol=2e-3)
    c, _ = centroid_table(spec, np.array([-1.0, 30.0]), 2)
    np.testing.assert_allclose(c, [[0, 0], [2, -3]])  # holds before the first, after the last


def test_topology_from_networkx_digraph():
    import networkx as nx

    g = nx.DiGraph([(1, 2), (2, 3), (3, 1)])
    topo = Topology.from_digraph(g)
    assert topo.ids == (1, 2, 3) and topo.is_strongly_connected()
    assert topo.in_neighbour_ids(1) == (3,)
