"""The robots' physics as a process: measurements out, commands in.

Lock-step: step s is published, then the plant waits for every live robot's command of
step s. Realtime: the plant ticks at ``1/dt``, integrates each robot with its own commands
as they arrive and publishes each robot's latest position (see :func:`_realtime`).
"""

from __future__ import annotations

import json
import logging
import resource
import time
from collections import Counter
from functools import partial
from pathlib import Path

import numpy as np

from ..design import TeamDesign
from ..errors import GaveUp
from ..outputs import writable_dir
from ..plants import make_plant
from ..scenario import load_scenario
from ..sim.plant import CHUNK, PlantInputs, ProximitySensor, proximity
from .auth import load_credentials, member
from .checkpoint import PlantRecord, find_checkpoint
from .control import ControlGate, encode_control
from .messages import claimed_id, decode_command
from .transport import (
    Arrivals,
    check_endpoints,
    key,
    open_session,
    publisher,
    sign_json,
    wait_for_peers,
)
from .wire import WireError, drop

log = logging.getLogger(__name__)


def run_plant(scenario_path: str, listen: list[str], connect: list[str], out_dir: str,
              peers: int, timeout: float = 2.0, keys: str | None = None,
              clock: str = "lockstep", mode: str = "peer", plant=None) -> None:
    """Run the plant (``mode`` and ``peers`` as for :func:`~.robot_proc.run_robot`).
    Lock-step: a robot whose command has not come within ``timeout`` s applies nothing, and
    the plant stops waiting for it until it speaks again. Realtime: the plant waits
    ``timeout`` s after the last period for late commands (after any robot last moved, if
    that is later: a team running behind its clock finishes). ``plant``: the robot model
    (:func:`~swarmftc.plants.plant_factory`), stepped through the same interface as in the
    simulators."""
    check_endpoints(listen, connect)   # before the design and the wait
    writable_dir(out_dir)
    sc = load_scenario(scenario_path)
    d = TeamDesign(sc)
    from .launch import check_plant_clock

    check_plant_clock(d, clock)
    team, m, n = sc.name, d.m, d.dim
    inputs = PlantInputs(d)
    signer = verifier = None
    if keys is not None:
        signer, verifier = load_credentials(keys, member(None))
    arrivals = Arrivals(polled=clock == "realtime")
    cond = arrivals.cond
    cmds: dict[int, dict[int, np.ndarray]] = {}
    ready: dict[int, str] = {}   # robot ID -> the nonce of its latest ready message
    dropped: Counter[str] = Counter()
    readies = ControlGate("ready", team, verifier, dropped)
    started, send_start = False, None   # the start signal, once sent (re-sent on demand)
    known = set(d.ids)

    def take_command(claimed_key: str, data: bytes) -> None:
        try:
            claimed = claimed_id(claimed_key)
            step, u = decode_command(data, claimed, n, verifier)
        except WireError as exc:
            drop(dropped, exc.reason, "command", exc)
            return
        cmds.setdefault(step, {}).setdefault(claimed, u)

    def take_ready(claimed_key: str, data: bytes) -> None:
        try:
            claimed = claimed_id(claimed_key)
            if claimed not in known:
                raise WireError("unknown_sender", f"ready from {claimed}, not in the team")
        except WireError as exc:
            drop(dropped, f"control_{exc.reason}", "ready message", exc)
            return
        msg = readies.offer(data, claimed)
        if msg is None:
            return
        if started:   # it missed the start, or it was restarted: it hears the start either way
            send_start()
        else:
            ready[claimed] = msg["nonce"]

    def read() -> int:
        """Decode what has arrived (with ``cond`` held); returns how many messages came."""
        items = arrivals.take()
        for kind, claimed_key, data in items:
            (take_command if kind == "cmd" else take_ready)(claimed_key, data)
        return len(items)

    def give_up(why: str) -> GaveUp:
        """The plant's log of a run it could not start, and the error saying why."""
        path = Path(out_dir) / "plant.npz"
        np.savez(path, dropped=json.dumps(dict(dropped)), gave_up=why, clock=clock,
                 scenario_json=sc.model_dump_json())
        return GaveUp(f"plant: {why}; log written to {path}")

    bodies = make_plant(d, inputs.x0, plant, [inputs.seed])
    resume = None
    if clock == "realtime":   # a restarted plant resumes its run (runtime.checkpoint)
        resume = find_checkpoint(out_dir, sc.model_dump_json(), (d.n_steps + 1) * d.dt)
        if resume is not None and bodies.STATE is None:
            raise GaveUp(f"plant: {type(bodies).__name__} cannot resume a run")
        if resume is not None:
            bodies.restore(resume["state"])
            log.warning("plant: resuming the run of t0 = %.3f from the checkpoint in %s "
                        "(robots at steps %d to %d)", resume["t0"], out_dir,
                        resume["k"].min(), resume["k"].max())
    _warm_up(d, inputs, plant)   # compile now: a plant that stalls after the start starves
    try:
        session = open_session(listen, connect, mode)   # every robot of measurements
    except GaveUp as exc:   # no router
        raise give_up(str(exc)) from None
    try:
        # realtime: a FIFO of FIFO_PERIODS periods of every robot's commands, so that no
        # command is lost; if the plant stalls for longer, Zenoh waits
        subs = [arrivals.subscribe(session, key(team, "cmd", "*"), "cmd", fifo=FIFO_PERIODS * m),
                arrivals.subscribe(session, key(team, "ctl", "ready", "*"), "ready")]
        pubs = {rid: publisher(session, key(team, "meas", rid)) for rid in d.ids}
        start = session.declare_publisher(key(team, "ctl", "start"))
        try:
            wait_for_peers(session, peers, READY_TIMEOUT, mode)
        except TimeoutError as exc:
            if resume is None:
                raise give_up(f"{exc} within {READY_TIMEOUT:g} s") from None
            log.warning("plant: %s; resuming with those there are", exc)
        if resume is None:
            with cond:
                end = time.monotonic() + READY_TIMEOUT
                while (read(), len(ready))[1] < m and time.monotonic() < end:
                    cond.wait(0.01)
                nonces = {str(r): v for r, v in ready.items()}
            if len(nonces) < m:
                missing = [r for r in d.ids if r not in ready]
                raise give_up(f"robots {missing} not ready within {READY_TIMEOUT:g} s "
                              f"(refused: {dict(dropped)})")
            t0 = time.time() + START_DELAY
        else:
            t0, nonces = resume["t0"], resume["nonces"]

        def send_start() -> None:   # freshly stamped each time: a repeat is not a replay
            start.put(encode_control("start", team, "plant", {"t0": t0, "nonces": nonces},
                                     signer, [member(r) for r in d.ids]))

        started = True
        if resume is None:
            send_start()
            tmp = Path(out_dir) / "start.json.tmp"   # whole or absent: readers poll it
            tmp.write_text(json.dumps({"t0": t0}))
            tmp.replace(Path(out_dir) / "start.json")
            time.sleep(START_DELAY)  # let every robot's initial estimate reach its neighbours

        def publish(s: int, pos: np.ndarray, rid: int, near: list | None = None) -> None:
            msg = {"step": s, "pos": pos.tolist(), "wall": time.time()}
            if near is not None:   # the robot's proximity reading ([safety])
                msg["near"] = near
            pubs[rid].put(sign_json(msg, signer, (member(rid),)))

        cpu0 = time.process_time()
        record = None
        if clock == "lockstep":
            xs, us, stats = _lockstep(d, inputs, bodies, publish, cond, read, cmds, timeout,
                                      t0)
        else:
            record = PlantRecord(out_dir, (d.n_steps + 1, m, n), resume is not None)
            checkpoint = partial(record.save, t0=t0, nonces=nonces,
                                 scenario_json=sc.model_dump_json())
            xs, us, stats = _realtime(d, inputs, bodies, publish, cond, read, cmds, timeout,
                                      t0, (record, checkpoint, resume))
        wheels = {} if getattr(bodies, "clipped", None) is None else {
            "clipped": bodies.clipped[0]}   # periods with a wheel clipped, per robot
        np.savez(Path(out_dir) / "plant.npz", x=np.array(xs), u=np.array(us),
                 dropped=json.dumps(dict(dropped)), t0=t0, clock=clock,
                 scenario_json=sc.model_dump_json(), cpu=time.process_time() - cpu0,
                 max_rss=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
                 resumed=resume is not None, **wheels, **stats)
        if record is not None:
            record.close()
        for sub in subs:
            sub.undeclare()
    finally:
        session.close()


START_DELAY = 0.5  # s from the start signal to step 0
READY_TIMEOUT = 60.0  # s the plant waits for its peers, then for every robot's ready
FIFO_PERIODS = 100  # periods of commands the realtime plant's subscription holds
POLL = 0.001  # s between the realtime plant's looks for commands between ticks


def _warm_up(d, inputs: PlantInputs, plant) -> None:
    """Step a throwaway plant once and draw one chunk of inputs, so that every compiled
    kernel the run uses is loaded before the start signal."""
    spare = make_plant(d, inputs.x0, plant, [inputs.seed])
    _, gain, bias = inputs.chunk(0, 1)
    spare.step(np.zeros((1, d.m, d.dim)), gain[:1], bias[:1], **inputs.wheels_at(0))


def _wire_rows(reading: dict[int, np.ndarray] | None) -> list | None:
    """A proximity reading (:func:`~swarmftc.sim.plant.proximity`) as the measurement
    message carries it: rows [ID, position (n), velocity (n)]; None without ``[safety]``."""
    if reading is None:
        return None
    return [[rid, *r.ravel().tolist()] for rid, r in reading.items()]


def _lockstep(d, inputs, bodies, publish, cond, read, cmds, timeout, t0):
    m, n = d.m, d.dim
    total = d.n_steps + 1
    x = bodies.positions[0]
    xs, us = np.zeros((total, m, n)), np.zeros((total, m, n))
    missing = 0
    dead: set[int] = set()  # robots that sent nothing for a whole timeout
    sensor = ProximitySensor(d, x) if d.scenario.safety is not None else None
    for s, noise, gain, bias in inputs.steps():
        near = None if sensor is None else _wire_rows(sensor.read(x))
        for p, rid in enumerate(d.ids):
            publish(s, x[p] + noise[p], rid, near)
        with cond:
            alive = [r for r in d.ids if r not in dead]
            cond.wait_for(lambda s=s, alive=alive: (read(), all(r in cmds.get(s, {})
                                                                for r in alive))[1],
                          timeout=timeout)
            got = cmds.pop(s, {})
        dead |= {r for r in alive if r not in got}
        dead -= set(got)
        u = np.zeros((m, n))
        for p, rid in enumerate(d.ids):
            if rid in got:
                u[p] = got[rid]
            else:
                missing += 1   # a silent robot applies nothing
        xs[s], us[s] = x, u
        bodies.step(u[None], gain[None], bias[None], **inputs.wheels_at(s))
        x = bodies.positions[0]
    return xs, us, {"missing": missing, "missed": 0}


def _realtime(d, inputs, bodies, publish, cond, read, cmds, timeout, t0, keep):
    """Ticks at wall time t0 + s dt. Each robot's motion is integrated step by step with
    *its own* commands, in order, as they arrive (its actuators are on board: no command is
    skipped or applied twice), and its new position is published at once, tagged with its
    own step; between ticks the plant looks for commands every :data:`POLL` s, so that a
    robot running behind its clock catches up at the pace of its messages, not of the
    ticks. At each tick every robot that did not move since the last one is sent its
    latest position again. A robot that sends no more commands does not move any more.
    ``keep``: the records (:class:`~swarmftc.runtime.checkpoint.PlantRecord`), the
    checkpoint writer and the checkpoint resumed from (or None)."""
    m, dt = d.m, d.dt
    total = d.n_steps + 1
    record, checkpoint, resume = keep
    stepper = _Stepper(d, bodies, inputs, cmds, record.xs, record.us)
    k, vel = stepper.k, stepper.vel
    moved = np.zeros(m, dtype=bool)   # robots that moved since the last tick
    safety = d.scenario.safety is not None
    missed = 0
    s = 0
    last_progress = t0   # wall time a robot last moved
    if resume is not None:   # the ticks of the outage are gone; each robot resumes its steps
        k[:], vel[:] = resume["k"], resume["vel"]
        s = max(resume["tick"] + 1, int((time.time() - t0) / dt))
        last_progress = time.time()
    first = s

    def send(which) -> None:
        x = bodies.positions[0]
        near = _wire_rows(proximity(d.ids, x, vel)) if safety else None
        for p in which:
            q = min(int(k[p]), total - 1)
            noise, _, _ = stepper.tables.at(q)
            publish(q, x[p] + noise[p], d.ids[p], near)

    def step(forget: bool) -> np.ndarray:
        """Step every robot whose commands are in; returns those stepped."""
        nonlocal last_progress
        with cond:
            if not read() and not forget:
                return np.zeros(0, dtype=np.int64)
            stepped = stepper.step_due()
            if forget:   # commands of steps every robot has passed, and empty steps
                for q in [q for q, got in cmds.items() if not got or q < k.min()]:
                    del cmds[q]
        if len(stepped):
            last_progress = time.time()
            moved[stepped] = True
        return stepped

    while True:
        tick = t0 + s * dt
        while (now := time.time()) < tick:   # commands between ticks, at once
            time.sleep(min(POLL, tick - now))
            stepped = step(forget=False)
            if len(stepped):
                send(stepped)
        if now > tick + dt:
            missed += 1
        stepped = step(forget=True)
        if s >= total and (k.min() >= total or time.time() > last_progress + timeout):
            break   # every command in, or none for timeout s after the last tick
        send(range(m) if s == first else [*stepped, *np.flatnonzero(~moved)])
        moved[:] = False
        stepper.tables.forget(int(k.min()))
        if bodies.STATE is not None:
            checkpoint(s, k, vel, bodies.state)
        s += 1
    unfinished = [rid for p, rid in enumerate(d.ids) if k[p] < total]
    x, xs = bodies.positions[0], record.xs
    for p in range(m):  # a robot that stopped holds its last position
        xs[k[p]:, p] = x[p]
    return xs, record.us, {"missing": int(np.sum(total - k)), "missed": missed,
                           "unfinished": json.dumps(unfinished)}


class _Stepper:
    """The realtime plant's integration: each robot on its own next step ``k`` (m,), with
    its velocity over its last step ``vel`` (m, n) (for proximity), recording true
    positions and applied commands into ``xs``, ``us`` (steps, m, n)."""

    def __init__(self, d, bodies, inputs, cmds: dict, xs: np.ndarray, us: np.ndarray):
        m, n = d.m, d.dim
        self.d, self.bodies, self.inputs, self.cmds = d, bodies, inputs, cmds
        self.xs, self.us = xs, us
        self.total = d.n_steps + 1
        self.tables = _Tables(inputs, self.total)
        self.k = np.zeros(m, dtype=np.int64)
        self.vel = np.zeros((m, n))
        self._u = np.zeros((1, m, n))   # the commands stepped together, the others' zero
        self._gain, self._bias = np.ones((1, m)), np.zeros((1, m, n))
        self._due = np.zeros((1, m), dtype=bool)   # the robots stepped
        self._wheels = (np.ones((1, m, 2)), np.zeros((1, m, 2))) if inputs.wheel_faults else None

    def step_due(self) -> np.ndarray:
        """Step, together, every robot whose next command has arrived, until none has;
        returns the positions of the robots stepped."""
        d, k, cmds, due = self.d, self.k, self.cmds, self._due
        stepped = np.zeros(len(k), dtype=bool)
        while True:
            due[0] = [k[p] < self.total and rid in cmds.get(int(k[p]), {})
                      for p, rid in enumerate(d.ids)]
            if not due.any():
                return np.flatnonzero(stepped)
            x = self.bodies.positions[0]
            for p in np.flatnonzero(due[0]):
                q = int(k[p])
                u = cmds[q].pop(d.ids[p])
                _, gain, bias = self.tables.at(q)
                self.xs[q, p], self.us[q, p] = x[p], u
                self._u[0, p], self._gain[0, p], self._bias[0, p] = u, gain[p], bias[p]
                if self._wheels is not None:
                    w_gain, w_bias = self.inputs.wheels_at(q)["wheels"]
                    self._wheels[0][0, p], self._wheels[1][0, p] = w_gain[0, p], w_bias[0, p]
            before = x.copy()
            self.bodies.step(self._u, self._gain, self._bias, active=due,
                             **({"wheels": self._wheels} if self._wheels is not None else {}))
            x = self.bodies.positions[0]
            self.vel[due[0]] = (x[due[0]] - before[due[0]]) / d.dt
            k += due[0]
            stepped |= due[0]
            self._u[:] = 0.0


class _Tables:
    """Noise and fault effects of any step, chunk by chunk (:class:`PlantInputs` order)."""

    def __init__(self, inputs, total: int):
        self.inputs, self.total = inputs, total
        self.chunks: dict[int, tuple] = {}
        self.next = 0

    def at(self, step: int):
        c = step // CHUNK
        while self.next <= c:
            first = self.next * CHUNK
            self.chunks[self.next] = self.inputs.chunk(first, min(CHUNK, self.total - first))
            self.next += 1
        noise, gain, bias = self.chunks[c]
        j = step - c * CHUNK
        return noise[j], gain[j], bias[j]

    def forget(self, before: int) -> None:
        for c in [c for c in self.chunks if (c + 1) * CHUNK <= before]:
            del self.chunks[c]
