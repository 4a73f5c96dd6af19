"""Parts of the runtime in one process: Zenoh's arrival stamps, polled subscriptions, and
the realtime robot's plan preparation (no robot processes)."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import swarmftc
from conftest import base_dict
from swarmftc.design import TeamDesign
from swarmftc.robot import RobotNode

zenoh = pytest.importorskip("zenoh")

from swarmftc.runtime.robot_proc import _Planner  # noqa: E402
from swarmftc.runtime.transport import (  # noqa: E402
    RING,
    Arrivals,
    arrival_time,
    open_session,
    stamped,
)


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def pair():
    """Two peer sessions linked on loopback."""
    ep = f"tcp/127.0.0.1:{_port()}"
    a = open_session([ep], [])
    b = open_session([], [ep])
    deadline = time.monotonic() + 10
    while not list(b.info.peers_zid()) and time.monotonic() < deadline:
        time.sleep(0.02)
    yield a, b
    b.close()
    a.close()


def test_a_client_waits_for_its_router_then_gives_up_naming_it(monkeypatch):
    """A client started before its router connects once the router listens (launch starts
    them together; across hosts nothing orders them); with none it gives up in
    ROUTER_WAIT s, one line naming the endpoint."""
    from swarmftc.errors import GaveUp
    from swarmftc.runtime import transport

    ep = f"tcp/127.0.0.1:{_port()}"
    routers = []
    later = threading.Timer(1.0, lambda: routers.append(open_session([ep], [], "router")))
    later.start()
    t0 = time.monotonic()
    client = open_session([], [ep], "client")
    later.join()
    assert time.monotonic() - t0 >= 0.9
    client.close()
    routers[0].close()
    monkeypatch.setattr(transport, "ROUTER_WAIT", 1.0)
    nobody = f"tcp/127.0.0.1:{_port()}"
    t0 = time.monotonic()
    with pytest.raises(GaveUp, match=f"no Zenoh router answered at {nobody} within 1 s"):
        open_session([], [nobody], "client")
    assert 0.9 < time.monotonic() - t0 < 10.0


def _drain(sub, count: int, timeout: float = 5.0) -> list:
    got, deadline = [], time.monotonic() + timeout
    while len(got) < count and time.monotonic() < deadline:
        sample = sub.try_recv()
        if sample is None:
            time.sleep(0.005)
        else:
            got.append(sample)
    return got


def test_arrival_is_zenohs_receive_stamp_taken_before_python_polls(pair):
    """A stamped sample carries the time it reached the receiving session, which lies
    between its sending and the moment Python polled it (here 0.6 s later); an unstamped
    one falls back to the time of the call."""
    a, b = pair
    sub = b.declare_subscriber("t/x", zenoh.handlers.RingChannel(RING))
    pub = a.declare_publisher("t/x")
    time.sleep(0.3)   # let the declaration reach the publisher
    sent = time.time()
    pub.put(b"stamped", timestamp_instrumentation=stamped())
    pub.put(b"plain")
    time.sleep(0.6)
    polled = time.time()
    stamped_sample, plain = _drain(sub, 2)
    arrived = arrival_time(stamped_sample)
    assert bytes(stamped_sample.payload.to_bytes()) == b"stamped"
    assert sent - 0.002 <= arrived <= polled - 0.3   # received long before it was polled
    assert arrival_time(plain) >= polled


@pytest.mark.parametrize("polled, fifo, kept", [(True, 0, "newest"), (True, 256, "all"),
                                                (False, 0, "all")])
def test_arrivals_keep_what_their_channel_promises(pair, polled, fifo, kept):
    """What a loop gets from :class:`Arrivals` after 192 samples it did not take in time:
    a realtime robot's ring the newest RING (the older dropped, never a blocked Zenoh
    thread), the realtime plant's FIFO all of them, a lock-step callback all of them; in
    order, tagged with their kind and their key."""
    a, b = pair
    arrivals = Arrivals(polled)
    arrivals.subscribe(b, "t/ring", "cmd", fifo=fifo)
    pub = a.declare_publisher("t/ring")
    time.sleep(0.3)
    for q in range(3 * RING):
        pub.put(str(q).encode())
    time.sleep(1.0)   # all delivered (loopback takes milliseconds)
    with arrivals.cond:
        got = arrivals.take()
        assert arrivals.take() == []
    first = 2 * RING if kept == "newest" else 0
    assert [int(data) for _, _, data in got] == list(range(first, 3 * RING))
    assert {(kind, meta) for kind, meta, _ in got} == {("cmd", "t/ring")}


def _team(tmp_path, m: int = 8):
    data = base_dict(sim={"duration": 5.0, "dt": 0.01, "seed": 2})
    data["team"]["ids"] = list(range(1, m + 1))
    data["graph"] = {"kind": "ring_chords"}
    data["faults"] = []
    from test_scenario_errors import _toml

    path = tmp_path / "team.toml"
    path.write_text(_toml(data))
    return TeamDesign(swarmftc.load_scenario(path))


def test_the_planner_prepares_the_roster_a_pending_resize_leaves(tmp_path):
    """After an isolation, the roster without the isolated robot is planned on the planner's
    thread, and the switch to it at the resize's step derived, so the resize finds both in
    the design's cache; they are what the loop would have computed."""
    design = _team(tmp_path)
    node = RobotNode(design, 1)
    planner = _Planner(design)
    try:
        planner.ahead(node)          # nothing pending: nothing asked
        assert planner._asked == set()
        node.resize_at[3] = 120      # an isolation of position 3, resized at step 120
        planner.ahead(node)
        planner.ahead(node)          # asked once
        assert planner._asked == {frozenset({3})}
        deadline = time.monotonic() + 30
        while frozenset({3}) not in design._plans and time.monotonic() < deadline:
            time.sleep(0.01)
        assert frozenset({3}) in design._plans
        ready = design.plan(frozenset({3}))
        fresh = _team(tmp_path).plan(frozenset({3}))
        for name in ("live", "offsets", "steady"):
            np.testing.assert_array_equal(getattr(ready, name), getattr(fresh, name))
        np.testing.assert_array_equal(ready.decay.table, fresh.decay.table)
        assert (ready.decay.start, ready.decay.end) == (fresh.decay.start, fresh.decay.end)
        assert ready.hold_steps == fresh.hold_steps
        key = ("switch", frozenset(), frozenset({3}), 120)
        while key not in design._analysis and time.monotonic() < deadline:
            time.sleep(0.01)
        held, settle, steady = design._analysis[key]   # (this design derives switches)
        want = _team(tmp_path).switch(frozenset(), frozenset({3}), 120)
        assert settle == want[1]
        np.testing.assert_array_equal(held, want[0])
        np.testing.assert_array_equal(steady, want[2])
    finally:
        planner.close()


def test_what_the_planner_fails_to_prepare_is_logged(tmp_path, monkeypatch, caplog):
    """An error in the planner's thread is logged, with the roster it was preparing (its
    future is never read: before 2026-12-24 the error was dropped with it)."""
    design = _team(tmp_path)
    node = RobotNode(design, 1)
    planner = _Planner(design)

    def broken(excluded):
        raise ValueError("no plan today")

    monkeypatch.setattr(design, "plan", broken)
    try:
        with caplog.at_level("WARNING", logger="swarmftc.runtime.robot_proc"):
            node.resize_at[3] = 120
            planner.ahead(node)
            deadline = time.monotonic() + 30
            while not caplog.records and time.monotonic() < deadline:
                time.sleep(0.01)
        assert any("robots [4] was not prepared (ValueError: no plan today)" in r.getMessage()
                   for r in caplog.records)
    finally:
        planner.close()


def test_a_realtime_robot_derives_first_switches_before_it_starts(tmp_path):
    """``prepare_transitions`` derives the step-free part of the switch to every roster
    without one robot (what the planner otherwise derives at a first isolation, holding
    the GIL: the next periods started up to 15 ms late), within its time budget, and the
    plans of those rosters while the plan cache has room; a switch then finds it and
    gives what a fresh design gives."""
    design = _team(tmp_path)
    # fewer rosters kept than robots: their analyses evict each other, not the switches
    # (which shared their cache until 2026-12-24: a team of 20 robots kept 18)
    design.PLAN_CACHE = 4
    assert design.prepare_transitions(-1.0) == 0
    full = design.plan(frozenset())
    assert design.prepare_transitions(60.0) == design.m
    for l in range(design.m):
        assert design._transitions[(frozenset(), frozenset({l}))] is not None
    # the rosters' plans while the cache has room for one more: nothing evicted
    assert list(design._plans) == [frozenset(), frozenset({0}), frozenset({1})]
    assert design.plan(frozenset()) is full
    got = design.switch(frozenset(), frozenset({3}), 200)
    want = _team(tmp_path).switch(frozenset(), frozenset({3}), 200)
    assert got[1] == want[1]
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[2], want[2])


def test_the_plans_a_robot_prepares_fit_their_budget(tmp_path):
    """``prepare_transitions`` derives a roster's plan only while the plans kept and one
    more of the last one's size fit ``PREPARED_PLANS_BUDGET`` (a plan of a 100-robot team
    over 6,000 steps is about 70 MB): with room for two plans, the full roster's and one
    more are kept; the switches are all derived."""
    from swarmftc.design import _plan_nbytes

    design = _team(tmp_path)
    full = design.plan(frozenset())
    design.PREPARED_PLANS_BUDGET = 2 * _plan_nbytes(full)
    assert design.prepare_transitions(60.0) == design.m
    assert list(design._plans) == [frozenset(), frozenset({0})]
    assert all(design._transition_known(frozenset(), frozenset({l}))
               for l in range(design.m))


def test_the_switches_kept_fit_their_budget_and_the_others_are_derived_again(tmp_path):
    """The step-free parts of the switches are kept up to ``TRANSITION_BUDGET`` bytes, the
    oldest dropped first; a switch whose part was dropped derives it again, the same."""
    from swarmftc.design import _nbytes

    design = _team(tmp_path)
    first = design._transition_excess(frozenset(), frozenset({0}))
    design.TRANSITION_BUDGET = 3 * _nbytes(first)
    assert design.prepare_transitions(60.0) == design.m
    kept = [l for l in range(design.m) if design._transition_known(frozenset(), frozenset({l}))]
    assert kept == [design.m - 3, design.m - 2, design.m - 1]
    again = design._transition_excess(frozenset(), frozenset({0}))
    assert again[1] == first[1]
    np.testing.assert_array_equal(again[0], first[0])
    assert len(design._transitions) == 3


def test_plans_asked_from_two_threads_are_computed_once(tmp_path, monkeypatch):
    design = _team(tmp_path)
    from swarmftc.core import errordynamics as ed

    calls = []
    real = ed.residual_variance

    def counted(*args, **kwargs):
        calls.append(threading.get_ident())
        time.sleep(0.05)   # widen the window in which the second thread asks
        return real(*args, **kwargs)

    monkeypatch.setattr(ed, "residual_variance", counted)
    roster = frozenset({2, 5})
    out = [None, None]

    def ask(q):
        out[q] = design.plan(roster)

    threads = [threading.Thread(target=ask, args=(q,)) for q in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert out[0] is out[1] and len(calls) == 1


@pytest.mark.parametrize(("near", "kept"), [
    ([[1, 0.0, 0.0, 0.1, 0.0], [2, 0.3, 0.0, 0.0, 0.0]], True),
    ([[9, 0.0, 0.0, 0.1, 0.0]], False),            # an unknown robot
    ([[1, 0.0, float("nan"), 0.1, 0.0]], False),   # not finite
    ([[1, 0.0, 0.0]], False),                      # too short
    ([[True, 0.0, 0.0, 0.1, 0.0]], False),         # not an ID
    ("robots", False),                             # not rows
])
def test_proximity_readings_are_checked(near, kept):
    """A measurement with a malformed proximity reading is dropped whole and counted; a
    good one is kept by step and robot ID, as (position, velocity)."""
    import json

    from swarmftc.runtime.robot_proc import _Mailbox
    from swarmftc.runtime.wire import Inbox

    design = TeamDesign(swarmftc.scenario_from_dict(base_dict(safety={"min_distance": 0.1})))
    node = RobotNode(design, 1)
    inbox = Inbox("test", design.dim, design.ids, node.in_neighbours)
    box = _Mailbox(design, node, inbox, None)
    box._meas(json.dumps({"step": 3, "pos": [0.0, 0.0], "near": near}).encode(), 0.0)
    assert (3 in box.meas) == kept and (3 in box.near) == kept
    if kept:
        np.testing.assert_array_equal(box.near[3][1], [[0.0, 0.0], [0.1, 0.0]])
    else:
        assert inbox.dropped["measurement_malformed"] == 1


@pytest.mark.parametrize("model", ["single_integrator", "unicycle"])
def test_a_plant_restored_from_its_state_steps_as_the_original(model):
    """Plant.state / restore (what a restarted plant process resumes from): a plant
    restored from another's state mid-run then steps to the same bits."""
    from swarmftc.plants import make_plant
    from swarmftc.scenario import scenario_from_dict

    data = base_dict()
    if model == "unicycle":
        data["robot"] = {"model": "unicycle"}
    d = TeamDesign(scenario_from_dict(data))
    rng = np.random.default_rng(3)
    x0 = rng.normal(size=(1, d.m, d.dim))
    a, b = make_plant(d, x0, None, [1]), make_plant(d, x0 * 0.0, None, [2])
    gain, bias = np.ones((1, d.m)), np.zeros((1, d.m, d.dim))
    for _ in range(5):
        a.step(rng.normal(size=(1, d.m, d.dim)) * 0.1, gain, bias)
    b.restore(a.state())
    for _ in range(5):
        u = rng.normal(size=(1, d.m, d.dim)) * 0.1
        a.step(u, gain, bias)
        b.step(u, gain, bias)
    assert np.array_equal(a.positions, b.positions)
    for name in a.STATE:
        assert np.array_equal(getattr(a, name), getattr(b, name))


def test_the_plant_checkpoint_round_trips_and_refuses_what_it_cannot_resume(tmp_path,
                                                                            monkeypatch):
    """runtime.checkpoint: the records survive a process (memory-mapped), the checkpoint
    reads back; another scenario's or a long-ended run's checkpoint is refused with a
    message naming the file, and a finished run leaves none."""
    from swarmftc.errors import GaveUp
    from swarmftc.runtime import checkpoint as ck

    rec = ck.PlantRecord(tmp_path, (10, 3, 2), resume=False)
    rec.xs[:4] = 1.5
    state = {"x": np.arange(6.0).reshape(1, 3, 2)}
    t0 = time.time()
    rec.save(3, np.array([4, 4, 3]), np.ones((3, 2)), state, t0, {"1": "ab"}, "{scn}")
    del rec
    got = ck.find_checkpoint(tmp_path, "{scn}", run_length=10.0)
    assert got["tick"] == 3 and got["k"].tolist() == [4, 4, 3] and got["t0"] == t0
    assert got["nonces"] == {"1": "ab"} and np.array_equal(got["state"]["x"], state["x"])
    again = ck.PlantRecord(tmp_path, (10, 3, 2), resume=True)
    assert (again.xs[:4] == 1.5).all() and np.isnan(again.xs[4:]).all()
    with pytest.raises(GaveUp, match="another scenario"):
        ck.find_checkpoint(tmp_path, "{other}", run_length=10.0)
    monkeypatch.setattr(ck.time, "time", lambda: t0 + 10.0 + ck.GRACE + 1.0)
    with pytest.raises(GaveUp, match=r"ended .* ago"):
        ck.find_checkpoint(tmp_path, "{scn}", run_length=10.0)
    again.close()
    assert ck.find_checkpoint(tmp_path, "{scn}", run_length=10.0) is None
    assert list(tmp_path.iterdir()) == []


@given(delay=st.floats(0.0, 0.1), jitter=st.floats(0.0, 0.05),
       reads=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=30))
def test_the_proxy_holds_each_chunk_for_the_delay_and_never_reorders(delay, jitter, reads):
    """Inside the window a chunk read at ``now`` leaves at ``now + delay`` plus at most
    ``jitter``, and never before the chunk read before it; outside it, at once (unless an
    earlier chunk is still held)."""
    from swarmftc.runtime.delay_proxy import Latency

    lat = Latency(delay, jitter, seed=1, start=0.2, end=0.7)
    previous = 0.0
    for now in np.cumsum(reads):
        release = lat.release(float(now), previous)
        assert release >= previous and release >= now
        if 0.2 <= now < 0.7:
            assert release <= max(previous, now + delay + jitter) + 1e-12
            assert release >= now + delay
        else:
            assert release == max(now, previous)
        previous = release


def test_the_proxy_delays_a_loopback_round_trip_by_twice_its_delay(tmp_path):
    """A TCP echo through the proxy (20 ms each way): every round trip takes 40 ms and a
    little more, and a megabyte comes back whole and in order."""
    import subprocess
    import sys

    echo = socket.socket()
    echo.bind(("127.0.0.1", 0))
    echo.listen()

    def serve():
        conn, _ = echo.accept()
        with conn:
            while data := conn.recv(65536):
                conn.sendall(data)

    threading.Thread(target=serve, daemon=True).start()
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    proxy = subprocess.Popen([sys.executable, "-m", "swarmftc.runtime.delay_proxy", "--route",
                              f"127.0.0.1:{port}=127.0.0.1:{echo.getsockname()[1]}",
                              "--delay", "0.02"], stdout=subprocess.PIPE, text=True)
    try:
        assert proxy.stdout.readline().strip() == "ready"
        with socket.create_connection(("127.0.0.1", port)) as c:
            c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            trips = []
            for _ in range(10):
                t = time.perf_counter()
                c.sendall(b"x")
                assert c.recv(1) == b"x"
                trips.append(time.perf_counter() - t)
            assert min(trips) >= 0.040
            assert np.median(trips) < 0.040 + 0.05   # a shared machine: generous
            blob = np.random.default_rng(0).bytes(1 << 20)
            c.sendall(blob)
            back = bytearray()
            while len(back) < len(blob):
                back += c.recv(65536)
            assert bytes(back) == blob
    finally:
        proxy.kill()
        proxy.wait()
        echo.close()


def test_a_dead_process_live_record_becomes_its_log(tmp_path):
    """What a killed robot process left (its live record and JSON) is written as its log,
    with every step it ran and its events; a live process's record is left alone; a
    record without its JSON (killed before its first period) or one still being created
    is removed."""
    import subprocess
    import sys

    from swarmftc.runtime.robot_record import (
        LiveJSON,
        live_paths,
        new_steps,
        npz_fields,
        recover_logs,
    )

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    rec, side = live_paths(tmp_path, 3, dead.pid)
    rows = new_steps(50, 5, 2, rec)
    rows["estimate"][:20] = 1.5
    rows["r_norm"][:20] = np.arange(20)[:, None]
    rows.flush()
    small = {"events": [[12, 0, 1, 0]], "resizes": [], "late": 0, "missed": 2,
             "avoidance": [0, 0], "undecided": 7, "dropped": "{}", "gaps": "{}", "cpu": 1.0,
             "wall": 2.0, "gave_up": "", "t0": 5.0, "clock": "realtime", "scenario_json": "{}"}
    LiveJSON(side).write(small)
    mine = live_paths(tmp_path, 4)   # this (living) process's
    new_steps(50, 5, 2, mine[0])
    orphan = live_paths(tmp_path, 5, dead.pid)[0]
    new_steps(50, 5, 2, orphan)
    creating = orphan.with_name(f"robot-6.live-{dead.pid}.npy.part")   # killed creating it
    creating.write_bytes(b"")
    assert recover_logs(tmp_path) == [tmp_path / "robot-3.npz"]
    log = np.load(tmp_path / "robot-3.npz")
    assert "after step 19" in str(log["gave_up"]) and int(log["undecided"]) == 7
    np.testing.assert_array_equal(log["r_norm"][:20, 0], np.arange(20))
    assert np.isnan(log["r_norm"][20:]).all() and log["events"].tolist() == [[12, 0, 1, 0]]
    assert set(npz_fields(small)) <= set(log.files)
    assert not rec.exists() and not side.exists() and not orphan.exists()
    assert not creating.exists()
    assert mine[0].exists()   # alive: untouched


def test_a_live_record_appears_only_once_its_rows_read_as_unwritten(tmp_path):
    """A reader that finds a robot's live record (the live view polls for it) never sees
    rows that look written before the robot wrote them: the file is filled with each
    field's empty value (``meas_step`` -1) under another name, then renamed. (Created in
    place, its zero-filled rows read as written at step 0, and the live view's cursor
    jumped to the last row and stayed: the robot showed STALE for the whole run.)"""
    import threading

    from swarmftc.runtime.robot_record import live_paths, new_steps

    path = live_paths(tmp_path, 1)[0]
    seen: list[bool] = []
    done = threading.Event()

    def poll() -> None:
        while not done.is_set():
            for found in tmp_path.glob("robot-1.live-*.npy"):
                try:
                    rows = np.load(found, mmap_mode="r")
                except (OSError, ValueError):   # (without the fix: the header not yet)
                    continue
                seen.append(bool((rows["meas_step"][::1000] < 0).all()))

    reader = threading.Thread(target=poll)
    reader.start()
    try:
        rows = new_steps(300_000, 5, 2, path)   # about 0.1 GB: a fill that takes a while
    finally:
        done.set()
        reader.join()
    assert (rows["meas_step"] == -1).all() and path.exists()
    assert all(seen)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]   # nothing left besides



_NO_COMPILE_AFTER_LOAD = """
import json
import sys

import numpy as np
from numba.core.registry import CPUDispatcher

from swarmftc.design import TeamDesign
from swarmftc.robot import RobotNode
from swarmftc.runtime.robot_proc import load_kernels
from swarmftc.scenario import load_scenario

def compiled():
    return {f"{name}.{attr}": len(f.signatures)
            for name, mod in list(sys.modules.items()) if name.startswith("swarmftc")
            for attr, f in list(vars(mod).items()) if isinstance(f, CPUDispatcher)}

design = TeamDesign(load_scenario(sys.argv[1]).replace(**json.loads(sys.argv[2])))
load_kernels(design, design.ids[0])
before = compiled()
node = RobotNode(design, design.ids[0])   # what a robot's resizes run: one on its own
node.step(0, np.zeros(design.dim), {})    # (a silent teammate), one agreed by the team
node.exclude(design.ids[1], 1, "silent")
node.step(1, np.zeros(design.dim), {})
for row in range(design.m):
    design.transition(frozenset(), frozenset({2}), 6000, row)
design.detectors.stacked([frozenset({2})])
after = compiled()
assert "swarmftc.core.errordynamics._advance_ones" in after, sorted(after)
print("NEW", sorted(k for k, v in after.items() if v > before.get(k, 0)))
"""


@pytest.mark.parametrize("fdi", [{}, {"test": "glr", "block": 4}])
def test_a_robot_compiles_what_its_resizes_run_before_it_starts(fdi):
    """``load_kernels`` (each robot process, before its first period) leaves nothing for a
    resize to compile: on a fresh install a roster switch's kernels were compiled at the
    first resize, which stalled every realtime robot for seconds, and its teammates
    excluded healthy robots as silent (2026-12-24)."""
    import json
    import subprocess
    import sys

    paper = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"
    out = subprocess.run([sys.executable, "-c", _NO_COMPILE_AFTER_LOAD, str(paper),
                          json.dumps({"fdi": fdi})], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "NEW []" in out.stdout, out.stdout


def test_collect_names_a_damaged_or_foreign_log_and_how_to_go_on(tmp_path):
    """A log that is not an .npz archive, a truncated one, or one without the arrays a
    robot's log has: collect refuses with one line naming the file (and, for a robot's,
    that moving it aside collects the others), never numpy's pickle or zip errors."""
    import json

    from swarmftc.runtime.collect import CollectError, collect

    host = tmp_path / "host"
    host.mkdir()
    np.savez(host / "plant.npz", scenario_json=np.array(json.dumps(base_dict())),
             clock=np.array("lockstep"), x=np.zeros((1, 5, 2)), u=np.zeros((1, 5, 2)))
    cases = [(b"junk", "not an .npz archive"),
             ((host / "plant.npz").read_bytes()[:200], "not a readable swarmftc log")]
    for data, words in cases:
        (host / "robot-1.npz").write_bytes(data)
        with pytest.raises(CollectError, match=words) as exc:
            collect([host])
        assert "robot-1.npz" in str(exc.value) and "move it out" in str(exc.value)
    np.savez(host / "robot-1.npz", scenario_json=np.array(json.dumps(base_dict())),
             clock=np.array("lockstep"))
    with pytest.raises(CollectError, match=r"robot-1\.npz: a log without avoidance"):
        collect([host])
    (host / "plant.npz").write_bytes(b"junk")
    with pytest.raises(CollectError, match=r"plant\.npz: not a readable swarmftc log") as exc:
        collect([host])
    assert "move it out" not in str(exc.value)


def test_a_robot_process_with_an_id_not_in_its_scenario_exits_2_naming_the_ids(tmp_path):
    from typer.testing import CliRunner

    from conftest import PAPER
    from swarmftc.cli import app

    res = CliRunner().invoke(app, ["robot", "--scenario", str(PAPER), "--id", "0",
                                   "--connect", "tcp/127.0.0.1:9", "--out", str(tmp_path)])
    assert res.exit_code == 2, res.output
    assert "'--id' = 0" in res.output and "[1, 2, 3, 4, 5]" in res.output
    assert "Traceback" not in res.output and not list(tmp_path.iterdir())


def test_an_endpoint_zenoh_cannot_parse_or_bind_is_one_line_naming_its_option(tmp_path):
    """A malformed --connect (robot), an unknown protocol (plant) and a --listen port in use
    (router): exit status 2 with the option and endpoint named and Zenoh's reason without
    its Rust source paths; a malformed endpoint is refused before the robot compiles."""
    from typer.testing import CliRunner

    from conftest import PAPER
    from swarmftc.cli import app
    from swarmftc.runtime.transport import check_endpoints

    check_endpoints(["tcp/0.0.0.0:7447"], ["tcp/127.0.0.1:7447", "tcp/[::1]:7447"])
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    cases = [(["robot", "--scenario", str(PAPER), "--id", "1", "--connect", "garbage"],
              "'--connect' = 'garbage'", "must be of the form"),
             (["router", "--listen", f"tcp/127.0.0.1:{port}"],
              f"'--listen' = 'tcp/127.0.0.1:{port}'", "Address already in use")]
    try:
        for args, named, reason in cases:
            res = CliRunner().invoke(app, [*args, "--out", str(tmp_path)]
                                     if args[0] == "robot" else args)
            assert res.exit_code == 2, res.output
            text = " ".join(res.output.split())
            assert named in text and reason in text and "/root/.cargo" not in text, text
            assert "Traceback" not in text
    finally:
        busy.close()


@pytest.mark.parametrize("command", ["robot", "plant"])
def test_a_process_whose_log_cannot_be_written_exits_2_before_it_starts(command, tmp_path):
    from typer.testing import CliRunner

    from conftest import PAPER
    from swarmftc.cli import app

    taken = tmp_path / "taken"
    taken.write_text("")
    res = CliRunner().invoke(app, [command, "--scenario", str(PAPER), "--connect",
                                   "tcp/127.0.0.1:9", *(["--id", "1"] if command == "robot"
                                                        else []), "--out", str(taken)])
    assert res.exit_code == 2, res.output
    assert f"key '--out' = '{taken}'" in " ".join(res.output.split())
