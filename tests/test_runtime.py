"""The distributed runtime with real processes: a plant and one process per robot over
Zenoh on loopback (explicit endpoints, no multicast), lock-step clock."""

from __future__ import annotations

import json

import numpy as np
import pytest

import swarmftc
from conftest import base_dict
from test_scenario_errors import _toml

pytest.importorskip("zenoh")


def _short(tmp_path, fault_start=12.0, **sections):
    """A 20 s scenario file, robot 2 faulty from 12 s, on a ring with chords."""
    data = base_dict(**{"sim": {"duration": 20.0, "dt": 0.01, "seed": 4}, **sections})
    data["graph"] = {"kind": "ring_chords"}
    if data["faults"]:
        data["faults"][0]["start"] = fault_start
    path = tmp_path / "short.toml"
    path.write_text(_toml(data))
    return path


@pytest.mark.parametrize("topology", ["mesh", "router"])
def test_lockstep_processes_reproduce_the_simulation(tmp_path, topology):
    """Both topologies; through the router with the GLR test (deciding from 22.6 s), whose
    statistics the robots log as the simulation records them."""
    path = (_short(tmp_path) if topology == "mesh" else
            _short(tmp_path, 26.5, sim={"duration": 31.0, "dt": 0.01, "seed": 4},
                   fdi={"test": "glr"}))
    from swarmftc.runtime.launch import start_team

    team = start_team(path, tmp_path / "out", topology=topology)
    remote = team.wait(timeout=300)
    if topology == "router":
        assert team.router.poll() is not None   # stopped with the team
        assert len(team.endpoints) == 1 and "--mode" in team.cmds[1]
    local = swarmftc.simulate(swarmftc.load_scenario(path))
    names = ["x", "u", "r_norm", "mu", "xh"]
    if topology == "router":
        names += ["statistic", "statistic_limit"]
        assert np.isfinite(local.statistic[-600:]).mean() > 0.5
    for name in names:
        np.testing.assert_allclose(getattr(remote, name), getattr(local, name), atol=1e-9,
                                   rtol=0, equal_nan=True, err_msg=name)
    a, b = remote.summary(), local.summary()
    assert a["detections"] == b["detections"] and a["exclusions"] == b["exclusions"]
    assert a["resizes"] == b["resizes"] and a["final"]["team"] == [1, 3, 4, 5]
    assert a["backend"] == "zenoh-lockstep"
    work = tmp_path / "out" / "runtime"
    for rid in [1, 2, 3, 4, 5]:
        log = np.load(work / f"robot-{rid}.npz")
        assert int(log["late"]) == 0 and json.loads(str(log["dropped"])) == {}
        steps = log["meas_step"]   # every period marks its row written (the live view
        assert (steps == np.arange(len(steps))).all()   # reads those), with what it used
        assert np.isfinite(log["meas_used"]).all()
    assert int(np.load(work / "plant.npz")["missing"]) == 0


ROGUE = r"""
import json, sys, time
import numpy as np
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from swarmftc.robot import EstimateMessage
from swarmftc.runtime.transport import key, open_session
from swarmftc.runtime.wire import encode_estimate

team, eps = sys.argv[1], sys.argv[2].split(",")

class Forger:  # a key of its own, not the team's
    key = Ed25519PrivateKey.generate()
    def sign(self, data, to=()):
        return data + self.key.sign(data)

session = open_session([], eps)
captured, control = [], []
sub = session.declare_subscriber(key(team, "est", 3), lambda s: captured.append(
    s.payload.to_bytes()))
def genuine(sample):  # the team's own control messages (not this rogue's forgeries)
    data = sample.payload.to_bytes()
    if b"0000000000" not in data and b'{"t0"' not in data:
        control.append((str(sample.key_expr), data))
ctl = session.declare_subscriber(key(team, "ctl", "**"), genuine)
est, meas, cmd, start = (session.declare_publisher(key(team, *k)) for k in
                         [("est", 3), ("meas", 1), ("cmd", 1), ("ctl", "start")])
ready = {i: session.declare_publisher(key(team, "ctl", "ready", i)) for i in range(1, 6)}
seq = 10**9
while True:
    now = time.time()
    forged = {"v": 1, "kind": "start", "team": team, "sender": "plant", "wall": now,
              "t0": now + 0.2, "nonces": {str(i): "0" * 32 for i in range(1, 6)}}
    start.put(json.dumps({"t0": now + 0.2}).encode())                # the old, plain start
    start.put(json.dumps(forged).encode())                           # unsigned
    start.put(json.dumps(forged).encode() + bytes(18) + b"\x01\x00")  # a made-up tag
    for i, pub in ready.items():
        pub.put(json.dumps({"v": 1, "kind": "ready", "team": team, "sender": i,
                            "wall": now, "nonce": "0" * 32}).encode())
    starts = [c for c in control[-50:] if c[0].endswith("start")]
    for k, data in control[-5:] + starts[-1:]:                       # replayed, genuine
        (start if k.endswith("start") else ready[int(k.rsplit("/", 1)[1])]).put(data)
    fake = EstimateMessage(3, seq, 0, (1, 2, 3, 4, 5), np.full((5, 2), 100.0))
    seq += 1
    est.put(encode_estimate(fake, team, 0.01, signer=Forger()))   # forged as robot 3
    est.put(encode_estimate(fake, team, 0.01))                    # unsigned
    if captured:
        est.put(captured[-1])                                     # replayed
    meas.put(b'{"step": 5, "pos": [9.0, 9.0]}')
    cmd.put(b'{"step": 5, "sender": 1, "u": [9.0, 9.0]}')
    time.sleep(0.003)
"""


def test_rogue_process_cannot_inject_or_replay(tmp_path):
    """A keyless peer forges and replays estimates, measurements, commands, start and
    ready messages from the team's start-up to its end: every one is refused and counted,
    and the run is the simulation's."""
    import subprocess
    import sys

    path = _short(tmp_path)
    from swarmftc.runtime.launch import start_team

    team = start_team(path, tmp_path / "out")   # the rogue forges from the team's start-up on
    rogue = subprocess.Popen([sys.executable, "-c", ROGUE, "test", ",".join(team.endpoints)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        remote = team.wait(timeout=300)
    finally:
        rogue.kill()
        rogue.wait()
    local = swarmftc.simulate(swarmftc.load_scenario(path))
    for name in ["x", "u", "r_norm", "mu"]:
        np.testing.assert_allclose(getattr(remote, name), getattr(local, name), atol=1e-9,
                                   rtol=0, equal_nan=True, err_msg=name)
    work = tmp_path / "out" / "runtime"
    dropped = {rid: json.loads(str(np.load(work / f"robot-{rid}.npz")["dropped"]))
               for rid in [1, 2, 3, 4, 5]}
    for rid in (4, 5):  # the out-neighbours of robot 3 refuse the forged and replayed
        assert dropped[rid].get("bad_signature", 0) > 10, dropped[rid]
        assert dropped[rid].get("old_sequence", 0) > 10, dropped[rid]
    assert dropped[1].get("measurement_bad_signature", 0) > 10, dropped[1]
    for rid in [1, 2, 3, 4, 5]:  # forged starts refused, genuine ones replayed refused
        assert dropped[rid].get("control_bad_signature", 0) > 10, dropped[rid]
        assert dropped[rid].get("control_old_sequence", 0) > 10, dropped[rid]
    plant = json.loads(str(np.load(work / "plant.npz")["dropped"]))
    assert plant.get("bad_signature", 0) > 10, plant
    assert plant.get("control_bad_signature", 0) > 10, plant   # forged ready messages
    logs = "".join(team.outputs)
    assert "dropped message: bad_signature" in logs and "dropped command" in logs


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_crashed_robot_is_excluded_and_the_team_reforms(tmp_path, clock):
    """Robot 3's process dies at 12 s: its out-neighbours hear nothing for the silence
    timeout, exclude it, the exclusion travels with the rosters, the four re-form. Realtime:
    restarted with the same keys, it learns from the plant's start that the team started
    with its earlier process, stays out and says so (exit 4)."""
    path = _short(tmp_path, faults=[], runtime={"silence_timeout": 0.5})
    from swarmftc.runtime.launch import start_team

    team = start_team(path, tmp_path / "out", crash={3: 1200}, clock=clock)
    if clock == "realtime":   # restarted with the same keys while the run goes on
        import subprocess

        team.procs[3].wait(timeout=120)
        cmd = team.cmds[3]
        assert cmd[-2] == "--crash-at"   # the same command, without the crash
        again = subprocess.run(cmd[:-2], capture_output=True, text=True, timeout=90)
        assert again.returncode == 4, again.stderr[-2000:]
        assert "earlier process" in again.stderr and "Traceback" not in again.stderr
        written = again.stderr.rsplit("log written to ", 1)[1].split()[0]
        assert "earlier process" in str(np.load(written)["gave_up"])   # its log says why
    res = team.wait(timeout=300, may_fail=frozenset({3}))
    s = res.summary()
    dropped_3 = {(r["observer"], r["robot"]) for r in s["resizes"] if r["robot"] == 3}
    assert dropped_3 == {(1, 3), (2, 3), (4, 3), (5, 3)}
    assert all(r["time"] >= 12.0 for r in s["resizes"])
    assert [r for r in s["resizes"] if r["robot"] != 3] == []
    assert s["false_alarms"] == [] and s["final"]["team"] == [1, 2, 4, 5]
    assert s["final"]["formation_error"] < 0.05
    assert "silent" in "".join(team.outputs)
    # the killed process's log, recovered from its live record: every step it ran is there
    work = tmp_path / "out" / "runtime"
    crashed = np.load(work / "robot-3.npz")
    assert "ended without writing its log" in str(crashed["gave_up"])
    assert "after step 1199" in str(crashed["gave_up"])
    ran = np.isfinite(crashed["estimate"]).any(axis=(1, 2))
    assert ran[:1200].all() and not ran[1200:].any()
    assert np.isfinite(res.r_norm[1:1200, 2]).any(axis=1).all()
    assert np.isnan(res.r_norm[1200:, 2]).all()
    assert not list(work.glob("*.live-*"))   # every live record gone


def test_lockstep_processes_lose_the_same_messages_as_the_simulation(tmp_path):
    """Lossy links are emulated at each receiver from the same seeded draws: a lock-step
    run with 10 % loss on every link (60 % on 1 -> 2) equals the simulation of it."""
    path = _short(tmp_path, links={"loss": 0.1, "lossy": [{"link": [1, 2], "loss": 0.6}]})
    from swarmftc.runtime.launch import launch

    remote = launch(path, tmp_path / "out")
    local = swarmftc.simulate(swarmftc.load_scenario(path))
    for name in ["x", "u", "r_norm", "mu", "xh"]:
        np.testing.assert_allclose(getattr(remote, name), getattr(local, name), atol=1e-9,
                                   rtol=0, equal_nan=True, err_msg=name)
    s = remote.summary()
    assert s["false_alarms"] == [] and s["final"]["team"] == [1, 3, 4, 5]
    clean = swarmftc.simulate(swarmftc.load_scenario(path).replace(links={"loss": 0.0,
                                                                           "lossy": []}))
    assert not np.allclose(clean.r_norm, local.r_norm, equal_nan=True)


def test_realtime_processes_detect_isolate_and_reform(tmp_path):
    """Every process on its own 1/dt loop with the latest messages (no lock-step): robot 2's
    fault at 12 s is isolated by every teammate, the team re-forms without it, no false
    alarm. Timing is logged, not asserted (the machine is shared)."""
    path = _short(tmp_path)
    from swarmftc.runtime.launch import launch

    res = launch(path, tmp_path / "out", clock="realtime")
    s = res.summary()
    assert s["backend"] == "zenoh-realtime"
    mates = {d["observer"]: d["time"] for d in s["detections"] if d["observer"] != 2}
    assert sorted(mates) == [1, 3, 4, 5] and all(12.0 < t < 13.0 for t in mates.values())
    assert s["false_alarms"] == [] and s["final"]["team"] == [1, 3, 4, 5]
    assert s["final"]["formation_error"] < 0.05
    work = tmp_path / "out" / "runtime"
    for rid in [1, 2, 3, 4, 5]:
        log = np.load(work / f"robot-{rid}.npz")
        # Zenoh's receive stamp, after the send and well within the run
        assert len(log["latency"]) > 0 and np.all((log["latency"] > 0) & (log["latency"] < 5))
        assert np.nanmax(log["age"][1:]) < 5 and np.all(np.isfinite(log["meas_age"]))
        assert json.loads(str(log["dropped"])) == {}


def _stall(procs, seconds: float) -> None:
    import os
    import signal
    import time

    for p in procs:
        os.kill(p.pid, signal.SIGSTOP)
    time.sleep(seconds)
    for p in procs:
        os.kill(p.pid, signal.SIGCONT)


def test_realtime_team_rides_out_stalled_processes(tmp_path):
    """What a loaded machine does to a realtime team, done on purpose: two robots stopped
    for 0.3 s (their neighbours get stale estimates), then the plant (every robot gets
    stale measurements), then every process at once. Below the silence timeout none of
    this is a fault: no false alarm, and robot 2's fault at 12 s is still isolated."""
    import time

    path = _short(tmp_path)
    from swarmftc.runtime.launch import start_team

    team = start_team(path, tmp_path / "out", clock="realtime")
    try:
        t0 = team.started()
        plant, robots = team.procs[0], team.procs[1:]
        for at, procs in [(4.0, [robots[0], robots[3]]), (6.5, [plant]), (9.0, team.procs)]:
            time.sleep(max(0.0, t0 + at - time.time()))
            _stall(procs, 0.3)
    finally:
        res = team.wait(timeout=300)
    s = res.summary()
    assert s["false_alarms"] == [], s["false_alarms"]
    mates = {d["observer"] for d in s["detections"] if d["robot"] == 2 and d["observer"] != 2}
    assert mates == {1, 3, 4, 5} and s["final"]["team"] == [1, 3, 4, 5]
    work = tmp_path / "out" / "runtime"
    lags = [np.nanmax(np.load(work / f"robot-{rid}.npz")["lag"]) for rid in [1, 4]]
    assert min(lags) > 0.2   # the stalls did happen


def _same_as_simulation(remote, path):
    """The simulation of the scenario file ``path``, checked equal to ``remote``'s run."""
    local = swarmftc.simulate(swarmftc.load_scenario(path))
    for name in ["x", "u", "r_norm", "mu"]:
        np.testing.assert_allclose(getattr(remote, name), getattr(local, name), atol=1e-9,
                                   rtol=0, equal_nan=True, err_msg=name)
    return local


def test_lockstep_processes_filter_commands_as_the_simulation(tmp_path):
    """[safety]: the plant sends each robot its proximity reading with its measurement;
    every robot filters its own command as the team loops do (robot 2's bias carries it
    towards robot 4)."""
    data = base_dict(sim={"duration": 30.0, "dt": 0.01, "seed": 4}, initial={"spread": 0.05},
                     safety={"min_distance": 0.15},
                     faults=[{"robot": 2, "start": 15.0, "kind": "constant",
                              "value": [-0.0588, -0.0809]}])
    data["mission"]["formation"] = {"kind": "polygon", "radius": 0.3}
    path = tmp_path / "safe.toml"
    path.write_text(_toml(data))
    from swarmftc.runtime.launch import launch

    remote = launch(path, tmp_path / "out")
    local = _same_as_simulation(remote, path)
    a, b = remote.summary(), local.summary()
    assert a["detections"] == b["detections"] and a["false_alarms"] == []
    assert a["safety"]["closest_any"] >= 0.15 - 1e-3
    assert a["safety"] == b["safety"] and a["safety"]["collisions"] == []


def test_lockstep_processes_on_the_physics_engine(tmp_path):
    """robot.plant = "mujoco": the plant process steps the engine through the same plant
    interface, and a lock-step run equals the simulation (the engine is deterministic)."""
    pytest.importorskip("mujoco")
    from conftest import ROOT

    text = (ROOT / "scenarios" / "paper_mujoco.toml").read_text()
    assert "duration = 120.0" in text and "start = 60.0" in text
    path = tmp_path / "physics.toml"
    path.write_text(text.replace("duration = 120.0", "duration = 16.0")
                    .replace("start = 60.0", "start = 12.0"))
    from swarmftc.runtime.launch import launch

    remote = launch(path, tmp_path / "out")
    local = _same_as_simulation(remote, path)
    a, b = remote.summary(), local.summary()
    assert a["detections"] == b["detections"] and a["false_alarms"] == []
    assert a["robot"] == b["robot"] and a["robot"]["plant"] == "mujoco"


def test_collect_builds_the_launch_outputs_from_logs_on_separate_hosts(tmp_path):
    """The logs of a run, one directory per 'host': ``swarmftc collect`` writes the summary
    and time series that the run itself gives; logs of another run, a second plant or none
    are refused with one line naming the file."""
    import shutil

    import xarray as xr
    from typer.testing import CliRunner

    from swarmftc.cli import app
    from swarmftc.runtime.launch import start_team

    path = _short(tmp_path)
    remote = start_team(path, tmp_path / "out").wait(timeout=300)
    work = tmp_path / "out" / "runtime"
    hosts = []
    for name in ["plant", *(f"robot-{r}" for r in [1, 2, 3, 4, 5])]:
        host = tmp_path / "hosts" / name
        host.mkdir(parents=True)
        shutil.copy(work / f"{name}.npz", host)
        hosts.append(str(host))
    res = CliRunner().invoke(app, ["collect", *hosts, "--out", str(tmp_path / "c"),
                                   "--no-figures", "--quiet"])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert summary == json.loads(json.dumps(remote.summary()))
    with xr.open_dataset(tmp_path / "c" / "timeseries.nc") as ds:
        np.testing.assert_array_equal(ds["position"].values, remote.x)
        np.testing.assert_array_equal(ds["residual_norm"].values, remote.r_norm)
    # a robot's log of another run (its t0 differs), a second plant, no plant
    other = tmp_path / "hosts" / "other"
    other.mkdir()
    log = dict(np.load(work / "robot-3.npz"))
    log["t0"] = log["t0"] + 60.0
    np.savez(other / "robot-3.npz", **log)
    for dirs, words in [([*hosts[:3], str(other), *hosts[4:]], "different runs"),
                        ([*hosts, hosts[0] + "/"], "one plant.npz"),
                        (hosts[1:], "one plant.npz")]:
        res = CliRunner().invoke(app, ["collect", *dirs, "--out", str(tmp_path / "x")])
        assert res.exit_code == 2 and words in res.output, res.output
        assert "Traceback" not in res.output


def test_ctrl_c_on_launch_stops_every_process_and_says_where_the_logs_are(tmp_path):
    """SIGINT to `swarmftc launch` while the team runs: exit status 130, one line naming
    the logs' directory, and no process of the team (plant, robots) left running."""
    import os
    import time
    from pathlib import Path

    from conftest import interrupted_command

    path = _short(tmp_path)
    out = tmp_path / "out"
    code, text = interrupted_command(
        ["launch", str(path), "--out", str(out), "--quiet", "--no-figures"],
        lambda: bool(list((out / "runtime").glob("robot-*.live-*"))))
    assert code == 130, text
    assert f"their logs are in {out}/runtime" in " ".join(text.split()), text
    assert "Traceback" not in text
    time.sleep(1.0)
    left = []
    for entry in Path("/proc").iterdir():
        try:
            cmdline = (entry / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if entry.name.isdigit() and int(entry.name) != os.getpid() and str(out) in cmdline:
            left.append(cmdline.replace("\0", " "))
    assert not left, left
