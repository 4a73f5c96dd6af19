"""The team on separate hosts: the plant and each robot in a network namespace of its own
(its own interface and address, all on one bridge), started with the README's command
lines for separate machines, realtime clock; faults between the hosts; the outputs built
by ``collect`` from the logs each host kept. Needs root (CI has it)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import base_dict
from test_scenario_errors import _toml

pytest.importorskip("zenoh")
from swarmftc.runtime import testbed
from swarmftc.runtime.robot_proc import REALTIME_PHASE

pytestmark = pytest.mark.skipif(testbed.available() is not None,
                                reason=f"network namespaces: {testbed.available()}")


DT = 0.01       # s: the scenario's period
SILENCE = 1.0   # s: the scenario's silence timeout
# s: a silent robot is judged at most REALTIME_WAIT periods (0.2 s) after its period's start,
# and its last message arrived up to a period before the cut
JUDGE_SLACK = 0.3


def scenario(tmp_path, *, faults=True, duration=20.0, silence=SILENCE):
    """5 robots on a ring with chords, 20 s, robot 2 faulty from 12 s (unless ``faults``
    is False)."""
    data = base_dict(sim={"duration": duration, "dt": DT, "seed": 4},
                     runtime={"silence_timeout": silence})
    data["graph"] = {"kind": "ring_chords"}
    if faults:
        data["faults"][0]["start"] = 12.0
    else:
        data["faults"] = []
    path = tmp_path / "s.toml"
    path.write_text(_toml(data))
    return path


def _run(tmp_path, *, faults=True, silence=SILENCE, **faults_between_hosts):
    res, codes, events, logs = testbed.hosted_run(scenario(tmp_path, faults=faults,
                                                           silence=silence),
                                                  [1, 2, 3, 4, 5], tmp_path / "hosts",
                                                  **faults_between_hosts)
    return res.summary(), codes, events, logs


def resize_walls(tmp_path, resizes) -> list[float]:
    """Each resize's wall time, s after the run's ``t0``: the start of the observer's period
    (``t0 + (s + 1/2) dt`` plus its logged lag). A resize's ``time`` is its robot's step,
    and under load a realtime team runs behind its clock, paced by its messages (by 3 s,
    seen once in CI), while the cut and the silence timeout run on the wall clock."""
    lags = {i: np.load(tmp_path / "hosts" / f"robot-{i}" / f"robot-{i}.npz")["lag"]
            for i in {r["observer"] for r in resizes}}
    return [float(period_walls(lags[r["observer"]], round(r["time"] / DT))) for r in resizes]


def period_walls(lag: np.ndarray, steps, dt: float = DT) -> np.ndarray:
    """When periods ``steps`` of a realtime robot started (s after ``t0``): their slot
    ``(s + REALTIME_PHASE) dt`` plus the lag its log holds for them (``lag`` (steps,))."""
    steps = np.asarray(steps)
    return (steps + REALTIME_PHASE) * dt + lag[steps]


# s: the silence timeout for a 0.5 s cut. Back from the cut, robot 3 hears nothing for a
# while yet: its in-neighbours' TCP resends back off (RTO at least 0.2 s, doubling), so it
# heard nobody for 0.76-0.81 s idle and up to 1.17 s with three busy processes alongside.
# Its periods wait for those inputs (up to REALTIME_WAIT periods, 0.2 s, each) and a
# waiting period sends nothing: its out-neighbours missed it for 0.50-0.52 s in 3 runs of 3
# under that load (`benchmarks/bench_hosts.py --only cut --load 3`), but in one more run
# (this test, then with a 1 s timeout) for over 1 s, and it was excluded as silent.
CUT, CUT_SILENCE = 0.5, 1.5


def test_a_cut_shorter_than_the_silence_timeout_excludes_nobody(tmp_path):
    """Robot 3's interface down for 0.5 s mid-run, silence_timeout 1.5 s (what TCP and the
    periods' waits add to the cut: :data:`CUT_SILENCE`): nobody is excluded or isolated
    for it, and robot 2's fault is still isolated by every teammate."""
    s, codes, events, _ = _run(tmp_path, cut=(3, 6.0, CUT), silence=CUT_SILENCE)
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
    # by the wall clock: not before the cut plus the silence timeout, and soon after it
    walls = resize_walls(tmp_path, s["resizes"])
    assert all(6.0 + SILENCE - JUDGE_SLACK < w < 11.0 for w in walls), (walls, s["resizes"])
    assert s["final"]["team"] == [1, 2, 3, 5] and s["final"]["formation_error"] < 0.05
    assert "silent" in logs["robot-5.log"]


def excluded_by_each(resizes) -> dict[int, set[int]]:
    """Each observer's excluded robots, from the summary's resizes."""
    out: dict[int, set[int]] = {}
    for r in resizes:
        out.setdefault(r["observer"], set()).add(r["robot"])
    return out


SIDE_A, SIDE_B = {1, 2}, {3, 4, 5}


def test_a_split_leaves_each_side_consistent(tmp_path):
    """Robots 1, 2 and robots 3, 4, 5 cannot reach each other for 3 s (each still senses
    its own position: the plant reaches both sides), no fault. Each side excludes, as
    silent, exactly the robots of the other side that its members hear directly, and the
    exclusions travel within the side with the rosters, so that every member of a side
    ends with the same roster; nobody is isolated as faulty, and every robot still tracks
    its formation slot. After the split heals the sides stay apart (rosters only shrink)."""
    s, codes, events, logs = _run(tmp_path, faults=False, split=([1, 2], [3, 4, 5], 6.0, 3.0))
    assert codes == [0] * 6
    assert [e[1] for e in events] == ["split [1, 2] | [3, 4, 5] on",
                                      "split [1, 2] | [3, 4, 5] off"]
    assert s["false_alarms"] == [] and s["detections"] == []
    each = excluded_by_each(s["resizes"])
    # ring with chords: 1 hears 4, 5; 2 hears 1, 5; 3 hears 1, 2; 4 hears 2, 3; 5 hears 3, 4
    assert each == {1: {4, 5}, 2: {4, 5}, 3: {1, 2}, 4: {1, 2}, 5: {1, 2}}, each
    walls = resize_walls(tmp_path, s["resizes"])
    assert all(6.0 + SILENCE - JUDGE_SLACK < w < 12.0 for w in walls), (walls, s["resizes"])
    assert "silent" in logs["robot-1.log"] and "silent" in logs["robot-3.log"]


def test_the_plant_restarted_resumes_the_run(tmp_path):
    """The plant's process killed at 6 s and started again 1 s later with the same command
    line: it resumes from its checkpoint (positions, each robot's step, the clock), the
    robots re-send the commands it had not acknowledged, and the run goes on as if paused:
    robot 2's fault (12 s) is isolated by every teammate, nobody else is excluded, and
    collect builds the team's outputs from the logs (the plant's records complete)."""
    s, codes, events, logs = _run(tmp_path, restart=(0, 6.0, 1.0))
    assert codes == [0] * 6
    assert [e[1] for e in events] == ["host 0 process killed",
                                      "host 0 process started again"]
    assert "resuming the run" in logs["plant.log"]
    assert s["false_alarms"] == [], s["false_alarms"]
    assert {d["observer"] for d in s["detections"] if d["robot"] == 2} >= {1, 3, 4, 5}
    assert {r["robot"] for r in s["resizes"]} == {2} and s["final"]["team"] == [1, 3, 4, 5]
    assert s["final"]["formation_error"] < 0.05
    plant = np.load(tmp_path / "hosts" / "plant" / "plant.npz")
    assert bool(plant["resumed"]) and np.isfinite(plant["x"]).all()
    assert not (tmp_path / "hosts" / "plant" / "plant.checkpoint.npz").exists()


def test_loss_and_delay_between_hosts_raise_no_false_alarm(tmp_path):
    """5 % of the packets each host receives dropped and 20 ms added each way between the
    robots' hosts (the delay proxy; TCP's least retransmission timeout 10 ms, as the README
    advises for lossy links): every period still waits for its inputs, so the team runs
    behind its clock and decides on complete inputs only: no false alarm, nobody but robot
    2 excluded, robot 2 isolated by every teammate."""
    s, codes, events, _ = _run(tmp_path, loss=0.05, delay=0.02, rto_min=0.01)
    assert codes == [0] * 6
    assert any("delay 0.02 s" in e[1] for e in events)
    assert s["false_alarms"] == [], s["false_alarms"]
    assert {d["observer"] for d in s["detections"] if d["robot"] == 2} >= {1, 3, 4, 5}
    assert {r["robot"] for r in s["resizes"]} == {2} and s["final"]["team"] == [1, 3, 4, 5]
    assert s["final"]["formation_error"] < 0.05
