"""Graph generators of the [graph] table, and networkx graphs from Python."""

from __future__ import annotations

import networkx as nx
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarmftc
from conftest import base_dict
from swarmftc.topology import Topology


def _scenario(graph: dict, m: int = 6, tmp_path=None, **extra):
    data = base_dict(m=m, **{"faults": [], **extra})
    data["graph"] = graph
    source = str(tmp_path / "s.toml") if tmp_path is not None else "<dict>"
    return swarmftc.scenario_from_dict(data, source=source)


def _topo(sc) -> Topology:
    return Topology(tuple(sc.team.ids), sc.edges)


def test_ring_ring_chords_complete():
    ring = _scenario({"kind": "ring"}, fdi={"thresholds": "constant", "constant": 0.1})
    assert len(ring.edges) == 6 and _topo(ring).is_strongly_connected()
    assert set(_topo(ring).splitting_exclusions()) == set(range(1, 7))
    chords = _scenario({"kind": "ring_chords"})
    assert len(chords.edges) == 12 and _topo(chords).splitting_exclusions() == ()
    assert (1, 3) in chords.edges and (6, 2) in chords.edges
    complete = _scenario({"kind": "complete"})
    assert len(complete.edges) == 30


@settings(deadline=None)
@given(st.integers(4, 12), st.floats(1.0, 4.0), st.integers(0, 10_000), st.booleans())
def test_random_graphs_are_strongly_connected_seeded_and_sized(m, degree, seed, survivable):
    spec = {"kind": "random", "mean_in_degree": degree, "seed": seed, "survivable": survivable}
    a = _scenario(spec, m=m, fdi={"thresholds": "constant", "constant": 0.1})
    b = _scenario(spec, m=m, fdi={"thresholds": "constant", "constant": 0.1})
    assert a.edges == b.edges                               # seeded
    topo = _topo(a)
    assert topo.is_strongly_connected()
    assert len(a.edges) >= min(round(degree * m), m * (m - 1))
    if survivable:
        assert topo.splitting_exclusions() == ()
    else:
        assert len(a.edges) == min(round(degree * m), m * (m - 1))


def test_edge_list_file(tmp_path):
    (tmp_path / "g.txt").write_text("# ring\n1 2\n2,3\n3 4\n4 5\n5 6\n6 1  # back\n"
                                    "1 3\n2 4\n3 5\n4 6\n5 1\n6 2\n")
    sc = _scenario({"kind": "file", "path": "g.txt"}, tmp_path=tmp_path)
    assert sc.edges[:2] == ((1, 2), (2, 3)) and len(sc.edges) == 12
    (tmp_path / "bad.txt").write_text("1 2\n2 x\n")
    with pytest.raises(swarmftc.ScenarioError, match=r"bad\.txt:2") as info:
        _scenario({"kind": "file", "path": "bad.txt"}, tmp_path=tmp_path)
    assert info.value.key == "graph.path"
    with pytest.raises(swarmftc.ScenarioError, match="readable edge-list") as info:
        _scenario({"kind": "file", "path": "missing.txt"}, tmp_path=tmp_path)


def test_networkx_graph_from_python(paper_scenario):
    g = nx.DiGraph()
    ids = [1, 2, 3, 4, 5]
    g.add_edges_from((ids[p], ids[(p + q) % 5]) for q in (1, 2) for p in range(5))
    sc = paper_scenario.with_graph(g)
    assert set(sc.edges) == set(paper_scenario.edges)
    a, b = swarmftc.simulate(sc), swarmftc.simulate(paper_scenario)
    assert a.summary()["exclusions"] == b.summary()["exclusions"]


def test_check_reports_survivability_per_kind():
    ring = _scenario({"kind": "ring"}, fdi={"thresholds": "constant", "constant": 0.1})
    rep = swarmftc.TeamDesign(ring).report()
    assert rep["graph"]["kind"] == "ring"
    assert not any(rep["graph"]["exclusion_keeps_team_connected"].values())
    with pytest.raises(swarmftc.ScenarioError, match="split the team"):
        _scenario({"kind": "ring"}, faults=[{"robot": 2, "start": 5.0, "kind": "dead"}])


def test_unknown_graph_kind_and_keys():
    with pytest.raises(swarmftc.ScenarioError) as info:
        _scenario({"kind": "star"})
    assert info.value.key == "graph.kind"
    with pytest.raises(swarmftc.ScenarioError) as info:
        _scenario({"kind": "random", "mean_in_degree": 2.0, "sede": 3})
    assert info.value.key == "graph.sede"
