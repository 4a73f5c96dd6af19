"""``swarmftc launch --foxglove PORT`` (issue 16, item 5): a WebSocket client that speaks
the Foxglove SDK's protocol receives the live scene, residuals, diagnostics and /rosout
while the team runs, and the poses it receives are the robots' own measurements."""

from __future__ import annotations

import json
import socket
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from swarmftc.mcaplog import ros2, topics
from swarmftc.runtime.launch import launch

ROOT = Path(__file__).resolve().parents[1]
SUBPROTOCOL = "foxglove.sdk.v1"   # what the Foxglove SDK's server speaks (and Foxglove)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listen(port: int, until: threading.Event, got: dict, info: dict) -> None:
    from websockets.sync.client import connect

    deadline = time.monotonic() + 120
    while True:   # the server starts with the launch; retry until it listens
        try:
            ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                         open_timeout=5)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    subs: dict[int, dict] = {}
    channels: dict[int, dict] = {}
    retry: set[int] = set()   # channels the server did not know yet when we subscribed

    def subscribe(chans: list[dict]) -> None:
        new = [{"id": len(subs) + k, "channelId": c["id"]} for k, c in enumerate(chans)]
        subs.update({s["id"]: c for s, c in zip(new, chans)})
        ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))

    with ws:
        while not until.is_set():
            try:
                msg = ws.recv(timeout=0.5)
            except TimeoutError:
                msg = None
            except Exception:   # the server stopped with the run
                break
            if retry:   # under load the SDK may advertise a channel before it takes
                subscribe([channels[c] for c in sorted(retry)])   # subscriptions to it
                retry.clear()
            if msg is None:
                continue
            if isinstance(msg, str):
                j = json.loads(msg)
                info.setdefault(j["op"], []).append(j)
                if j["op"] == "advertise":
                    channels.update({c["id"]: c for c in j["channels"]})
                    subscribe(j["channels"])
                elif j["op"] == "status" and "unknown channel" in j.get("message", "").lower():
                    tail = j["message"].rsplit(":", 1)[-1].strip()
                    if tail.isdigit() and int(tail) in channels:
                        retry.add(int(tail))
            elif msg[0] == 1:   # message data: op, subscription id, log time, payload
                sub, _ = struct.unpack_from("<IQ", msg, 1)
                channel = subs[sub]
                got.setdefault(channel["topic"], []).append(
                    (channel["schemaName"], bytes(msg[13:])))


def _served(tmp_path, clock: str):
    """The paper's scenario, 14 s with the fault at 5 s, launched with ``--foxglove`` on
    ``clock`` while a client listens: (the run's Result, what arrived per topic, the
    server's JSON messages per op)."""
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    scenario = tmp_path / "live.toml"
    scenario.write_text(text.replace("duration = 120.0", "duration = 14.0")
                        .replace("start = 60.0", "start = 5.0"))
    port = _free_port()
    got: dict[str, list] = {}
    info: dict[str, list] = {}
    done = threading.Event()
    client = threading.Thread(target=_listen, args=(port, done, got, info), daemon=True)
    client.start()
    try:
        result = launch(scenario, tmp_path / "out", clock=clock, foxglove=port)
    finally:
        done.set()
        client.join(timeout=30)
    return result, got, info


def test_a_client_receives_the_live_run(tmp_path):
    # the fault at 5 s: a few seconds of all-OK diagnostics before it, even if the first
    # periods are slow (under load none came: a live record the view found while its robot
    # still filled it read as written up to its last row, and that robot stayed STALE;
    # new_steps now fills it under another name, test_runtime_parts; and with numba's
    # cache empty the first resize compiled kernels in every robot's loop, which stalled
    # the team and excluded healthy robots: load_kernels runs them now, 2026-12-24)
    result, got, info = _served(tmp_path, "realtime")
    ids = list(result.ids)
    assert info["serverInfo"][0]["name"] == "swarmftc"
    advertised = {c["topic"]: (c["schemaName"], c["encoding"], c["schemaEncoding"])
                  for a in info["advertise"] for c in a["channels"]}
    assert advertised == {t: (k, "cdr", "ros2msg") for t, k in topics(ids).items()}
    # every topic arrived, decodable as its ROS 2 type
    decoded = {t: [ros2.decode(b, k) for k, b in msgs] for t, msgs in got.items()}
    assert set(decoded) == set(topics(ids))
    assert len(decoded["/team/markers"]) >= 20          # 10 Hz over most of 14 s
    scene = decoded["/team/markers"][-1]
    assert len(next(mk for mk in scene.markers if mk.ns == "robots").points) == len(ids)
    residuals = [m.data for m in decoded["/observer_1/residual_norm"]]
    assert all(len(r) == len(ids) for r in residuals)
    assert np.isfinite(residuals[-1][[0, 2, 3, 4]]).all()
    # poses: the robots' own measurements, at the step the stamp names
    log = np.load(tmp_path / "out" / "runtime" / "robot-1.npz")
    dt = result.design.dt
    for m in decoded["/robot_1/pose"]:
        step = round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9) / dt)
        assert (m.pose.position.x, m.pose.position.y) == tuple(log["meas_used"][step])
    texts = [m.msg for m in decoded["/rosout"]]
    for d in result.detections:
        if d["observer"] != d["robot"]:
            assert f"robot {d['observer']} isolates robot {d['robot']}" in texts
    levels = [{s.name: s.level for s in m.status} for m in decoded["/diagnostics"]]
    assert any(all(v == ros2.OK for v in lv.values()) for lv in levels), (   # before the
        f"no all-OK diagnostics before the fault; the first levels: {levels[:30]}")  # fault
    others = [f"swarmftc/robot_{i}" for i in ids if i != 2]
    after = [lv for lv in levels if lv["swarmftc/robot_2"] == ros2.ERROR]
    assert result.exclusions and after   # excluded while the run was live
    assert all(lv[o] in (ros2.OK, ros2.WARN) for o in others for lv in after[:5])
    # once the processes end their records stop: STALE, as a viewer should see it
    assert levels[-1]["swarmftc/robot_1"] in (ros2.OK, ros2.WARN, ros2.STALE)


def test_a_lockstep_run_is_served_live_too(tmp_path):
    """``launch --foxglove`` with the default lock-step clock: its periods mark their rows
    written as realtime ones do, so the view sends every robot's pose and the team's
    diagnostics up to the run's end (before, it sent none)."""
    result, got, _ = _served(tmp_path, "lockstep")
    for rid in result.ids:
        poses = [ros2.decode(b, k) for k, b in got.get(f"/robot_{rid}/pose", [])]
        assert poses, rid
        assert poses[-1].header.stamp.sec >= 13   # up to the end of the 14 s run
    assert got.get("/diagnostics") and result.exclusions


def test_a_taken_port_is_a_clear_error(tmp_path):
    from swarmftc.design import TeamDesign
    from swarmftc.errors import ScenarioError
    from swarmftc.mcaplog.live import LiveView
    from swarmftc.scenario import load_scenario

    design = TeamDesign(load_scenario(ROOT / "scenarios" / "paper.toml"))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ScenarioError, match="--foxglove"):
            LiveView(design, tmp_path, port).start()


def test_the_live_view_sends_a_sequential_test_statistic(tmp_path):
    """With fdi.test = "glr" the live view sends each robot's statistic and log A from its
    live record (what the robot logged that period), on the channels topics() names; no
    server needed to check what it sends."""
    import swarmftc
    from swarmftc.design import TeamDesign
    from swarmftc.mcaplog.live import LiveView
    from swarmftc.runtime.robot_record import live_paths, new_steps

    sc = swarmftc.load_scenario(ROOT / "scenarios" / "paper.toml").replace(
        fdi={"test": "glr"}, faults=[], sim={"duration": 1.0})
    d = TeamDesign(sc)
    rows = {}
    for p, rid in enumerate(d.ids):
        rec = new_steps(d.n_steps + 1, d.m, d.dim, live_paths(tmp_path, rid)[0])
        rec["meas_step"][:3] = [0, 1, 2]
        rec["meas_used"][:3] = 0.1 * p
        rec["statistic"][2] = np.arange(d.m) + 10.0 * p
        rec["statistic_limit"][2] = 23.1
        rec.flush()
        rows[rid] = rec
    view = LiveView(d, tmp_path, port=0)
    sent: list[tuple[str, str, object]] = []
    view._send = lambda topic, kind, msg: sent.append((topic, kind, msg))
    view.update()
    stats = {t: m for t, k, m in sent if t.endswith("/test_statistic")}
    limits = {t: m for t, k, m in sent if t.endswith("/test_threshold")}
    assert set(stats) | set(limits) <= set(topics(d.ids, statistics=True))
    for rid in d.ids:
        np.testing.assert_array_equal(stats[f"/observer_{rid}/test_statistic"].data,
                                      rows[rid]["statistic"][2])
        np.testing.assert_array_equal(limits[f"/observer_{rid}/test_threshold"].data, 23.1)
    assert "/observer_1/test_statistic" not in topics(d.ids)   # the threshold test's
