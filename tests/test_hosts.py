"""The team on separate hosts: the plant and each robot in a network namespace of its own
(its own interface and address, all on one bridge), started with the README's command
lines for separate machines, realtime clock; faults between the hosts; the outputs built
by ``collect`` from the logs each host kept. Needs root (CI has it)."""

from __future__ import annotations

import pytest

from conftest import base_dict
from test_scenario_errors import _toml

pytest.importorskip("zenoh")
from swarmftc.runtime import testbed

pytestmark = pytest.mark.skipif(testbed.available() is not None,
                                reason=f"network namespaces: {testbed.available()}")


def scenario(tmp_path, *, faults=True, duration=20.0, silence=1.0):
    """5 robots on a ring with chords, 20 s, robot 2 faulty from 12 s (unless ``faults``
    is False)."""
    data = base_dict(sim={"duration": duration, "dt": 0.01, "seed": 4},
                     runtime={"silence_timeout": silence})
    data["graph"] = {"kind": "ring_chords"}
    if faults:
        data["faults"][0]["start"] = 12.0
    else:
        data["faults"] = []
    path = tmp_path / "s.toml"
    path.write_text(_toml(data))
    return path


def _run(tmp_path, *, faults=True, cut=None, loss=None):
    res, codes, events, logs = testbed.hosted_run(scenario(tmp_path, faults=faults),
                                                  [1, 2, 3, 4, 5], tmp_path / "hosts",
                                                  cut=cut, loss=loss)
    return res.summary(), codes, events, logs


def test_a_cut_shorter_than_the_silence_timeout_excludes_nobody(tmp_path):
    """Robot 3's interface down for 0.5 s mid-run (silence_timeout 1 s): nobody is excluded
    or isolated for it, and robot 2's fault is still isolated by every teammate."""
    s, codes, events, _ = _run(tmp_path, cut=(3, 6.0, 0.5))
    assert codes == [0] * 6
    assert [e[1] for e in events] == ["host 3 eth0 down", "host 3 eth0 up"]
    assert s["false_alarms"] == [], s["false_alarms"]
    assert {d["observer"] for d in s["detections"] if d["robot"] == 2} >= {1, 3, 4, 5}
    assert {r["robot"] for r in s["resizes"]} == {2} and s["final"]["team"] == [1, 3, 4, 5]
    assert s["final"]["formation_error"] < 0.05


def test_a_longer_cut_excludes_the_robot_as_silent_and_the_rest_reform(tmp_path):
    """Robot 4's interface down for 3 s (silence_timeout 1 s), no fault: its out-neighbours
    exclude it as silent, the exclusion reaches every teammate with the rosters, nobody is
    isolated, and the other four re-form; robot 4 learns it was excluded and leaves."""
    s, codes, _, logs = _run(tmp_path, faults=False, cut=(4, 6.0, 3.0))
    assert codes == [0] * 6
    assert s["false_alarms"] == [] and s["detections"] == []
    seen = {(r["observer"], r["robot"]) for r in s["resizes"]}
    assert {p for p in seen if p[0] != 4} == {(1, 4), (2, 4), (3, 4), (5, 4)}
    # robot 4, hearing nobody, excluded its own in-neighbours as silent (its side of the
    # partition); once it hears the rosters without itself it leaves
    assert {p for p in seen if p[0] == 4} <= {(4, 2), (4, 3)}
    assert all(6.9 < r["time"] < 11.0 for r in s["resizes"]), s["resizes"]
    assert s["final"]["team"] == [1, 2, 3, 5] and s["final"]["formation_error"] < 0.05
    assert "silent" in logs["robot-5.log"]
