"""One robot as a process: a :class:`~swarmftc.robot.RobotNode` plus the Zenoh transport.

Two clocks (``--clock``):

- ``lockstep``: period ``s`` runs when the plant's measurement of step ``s`` and each heard
  in-neighbour's estimate of step ``s-1`` have arrived (or after ``timeout``, with the
  latest it has). Reproducible: the same numbers as ``swarmftc run``.
- ``realtime``: the robot runs its own loop, period ``s`` at wall time
  ``t0 + (s + 1/2) dt`` (``t0`` comes with the plant's start signal), with what has
  arrived: the latest measurement (if it is of an older step, advanced by the robot's own
  commands since then: dead reckoning; each measurement is used once, and a period with no
  new one runs without, since reusing one reuses its noise: with a 0.5 s cut, a robot's
  own estimate followed one 2-sigma sample for 50 periods, and the 6 cm error its
  messages then carried made two teammates isolate it) and each in-neighbour's message
  of period ``s-1``
  unless the link model loses it (then it is omitted, as in the simulators). An
  in-neighbour whose message of ``s-1`` has not arrived is *late* and counts as lost. A
  period that ends after ``t0 + (s + 3/2) dt`` is *missed* (counted; the loop catches up,
  no period is skipped).

  A period whose inputs are not all there at its slot waits for them, up to
  ``REALTIME_WAIT`` periods past its slot (past its start, if it starts late), looking
  every ``POLL`` s; it does not wait for a sender quiet for over ``WAIT_QUIET`` s. An
  overloaded team (more work per period than its CPUs do in one) then runs behind its
  clock, paced by its messages as in lock-step, and keeps deciding on complete inputs;
  without the wait its robots drifted apart by seconds and made no decision at all
  (``benchmarks/bench_runtime.py``, 20 robots on 2 cores), and with waits of at most 5
  periods and 0.1 s, a busy loop holding one of the two cores left so many periods with a
  late input early in the run, while the estimates still converged, that healthy robots
  were isolated (8 to 43 false alarms per run): a missing message lets an observer's
  estimates drift from its neighbours', and the thresholds assume they stay together.

  A period that uses a measurement older than one step, or none that is new (a measurement
  is used once: such a period has no measurement term, and its own residual is not the one
  the thresholds are for; this once raised 231 false alarms in a run), or has a late
  in-neighbour, makes no FDI decision (counted as ``undecided``), nor do the fresh periods
  after it: at least ``REALTIME_SETTLE`` in a row, and ``SETTLE_PER_STALE`` for every
  stale period not yet paid for by a fresh one (so stale periods close together add up, to
  at most ``SETTLE_MAX`` s, which is also what the first periods owe: every process starts
  at once, and the estimates move fastest then). Residuals of such periods measure the
  staleness, and an overloaded team would otherwise exclude its own healthy members: a 0.3
  s stall of the plant, or of every process, raised false alarms with a fixed settling of
  5 periods, and none with it scaled
  (``tests/test_runtime.py::test_realtime_team_rides_out_stalled_processes``). A period
  that merely starts late still decides: the plant moves each robot by that robot's own
  steps, so a late period has the inputs of an on-time one. (Until this release a start
  more than half a period late also withheld decisions, a third of the undecided periods
  at 20 robots on 2 cores; a late in-neighbour's older message was used, at any age, and
  with it a lag error that far observers integrate over the slow modes of the graph.) A
  robot excludes a silent in-neighbour only once it has itself run ``REALTIME_SETTLE``
  periods on time: its own starvation would look like their silence.

  The statistical thresholds' initial-error term assumes the estimates converged in every
  period since the start; in a stale period they get less to converge on. A robot that
  has had ``b`` stale periods uses, in period ``s``, the thresholds of step ``s - b``
  where they are larger (:meth:`~swarmftc.robot.RobotNode.hold_thresholds`): the initial
  error has had only ``s - b`` full periods to decay (lossy periods do not make it grow:
  each is a sub-stochastic update). With 5 % packet loss between hosts (TCP delays what it
  retransmits, so most periods had a late in-neighbour) a robot otherwise isolated a
  healthy teammate at 1.96 s, its residual 0.034 m against a threshold already down to
  0.032 m.

Arrivals: in lock-step a Zenoh callback queues each message and wakes the loop; in realtime
the loop drains each subscription's ring of samples when a period starts (no Python runs
on Zenoh's threads). Either way a message's arrival time is Zenoh's own receive stamp
(:func:`~swarmftc.runtime.transport.arrival_time`), so the logged latency is the
network's, not the time the sample waited for Python. A realtime robot prepares the plan
of the roster a pending resize will leave on a thread of its own (:class:`_Planner`).

Lossy links (``[links]``) are emulated at the receiver: a message the link loses
(:func:`~swarmftc.core.links.delivered`) is received, then discarded, so a lock-step run
loses exactly the messages the simulators lose. While it runs, the robot keeps its log on
disk as it happens (:mod:`~swarmftc.runtime.robot_record`: a killed process loses
nothing); at the end it writes its log
(``robot-<id>.npz``: residuals, thresholds, estimates, commands, events, and timing:
``latency`` (s, send to arrival, per estimate message), ``age`` (steps x m, s from send
to use by sender position, NaN where none was used), ``meas_age`` and ``lag`` (per step:
the measurement's age at use, and how late the period started), ``cpu_period``).
"""

from __future__ import annotations

import json
import logging
import math
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

from ..core.links import delivered
from ..design import TeamDesign
from ..errors import GaveUp, ScenarioError
from ..outputs import writable_dir
from ..robot import RobotNode
from ..scenario import load_scenario
from .auth import load_credentials, member
from .control import ControlGate, encode_control, new_nonce
from .messages import decode_measurement
from .robot_record import (
    STEP_FIELDS,
    LiveJSON,
    live_paths,
    new_steps,
    npz_fields,
    recover_logs,
)
from .transport import (
    Arrivals,
    arrival_time,
    check_endpoints,
    key,
    open_session,
    publisher,
    sign_json,
    stamped,
    wait_for_peers,
)
from .wire import Inbox, WireError, drop, encode_estimate

log = logging.getLogger(__name__)

CLOCKS = ("lockstep", "realtime")
PLANT = (member(None),)
REALTIME_PHASE = 0.5  # robots run half a period after the plant's measurement
REALTIME_SETTLE = 5   # on-time periods with fresh inputs before FDI decisions resume
SETTLE_PER_STALE = 3  # fresh periods owed per stale one before FDI decisions resume
SETTLE_MAX = 1.0      # s, the most that can be owed
PREPARE_BUDGET = 2.0   # s a realtime robot derives first switches before it starts
START_TIMEOUT = 60.0  # s a robot announces itself ready before it gives up on a start
REALTIME_WAIT = 20.0  # periods past its slot a period waits for inputs still on their way
WAIT_QUIET = 0.3      # s: a sender quiet for longer is not waited for
RESEND_BEHIND = 20    # periods the plant's measurements lag before commands are re-sent
RESEND_EVERY = 0.25   # s the plant's measurements stay at one step before they are
RESEND_MAX = 500      # commands re-sent at once
KEEP_COMMANDS = 6000  # periods of commands a robot keeps for re-sending (60 s at 100 Hz)
POLL = 0.002          # s between looks at the subscriptions while a period waits


def _no_stamp(sample) -> float:
    """The arrival time of a message whose arrival is not used (measurements, start)."""
    return math.nan


class _Mailbox:
    """What has arrived (:class:`~swarmftc.runtime.transport.Arrivals`: polled in realtime,
    by callback in lock-step), decoded and checked by the robot's loop (:meth:`take`)."""

    def __init__(self, design: TeamDesign, node: RobotNode, inbox: Inbox, verifier,
                 polled: bool = False):
        self.design, self.inbox, self.verifier = design, inbox, verifier
        self.id, self.nonce = node.id, new_nonce()   # the start must carry this nonce
        self._ids = frozenset(design.ids)
        self._starts = ControlGate("start", design.scenario.name, verifier, inbox.dropped)
        self.restarted = False   # the plant's start names an earlier process of this robot
        self.arrivals = Arrivals(polled)
        self.cond = self.arrivals.cond
        self.meas: dict[int, tuple[np.ndarray, float]] = {}   # step -> (position, sent)
        self.near: dict[int, dict[int, np.ndarray]] = {}   # step -> proximity reading
        self.history: dict[int, dict[int, object]] = {j: {} for j in node.in_neighbours}
        self.heard_at = dict.fromkeys(node.in_neighbours, time.time())   # wall, delivered
        self.latency: list[float] = []   # s from sending to arrival, estimates
        self.meas_heard: int | None = None   # the step of the measurement that came last
        self.meas_at = -math.inf   # wall time it was taken from the subscription
        self.commands: dict[int, bytes] = {}   # step -> the command sent (for re-sending)
        self.start: dict | None = None
        self.seed = design.scenario.sim.seed
        self.me = design.topology.position(node.id)
        self._pos = {j: design.topology.position(j) for j in node.in_neighbours}
        self._loss = design.link_loss[self.me]   # (m,) by sender position
        self._readers = {"est": self._est, "meas": self._meas, "start": self._start}

    def subscribe(self, session, key_expr: str, kind: str):
        """Subscribe to ``key_expr``, whose samples are messages of ``kind`` (``"est"``,
        ``"meas"``, ``"start"``); only estimates need their arrival time."""
        meta = arrival_time if kind == "est" else _no_stamp
        return self.arrivals.subscribe(session, key_expr, kind, meta)

    def take(self) -> bool:
        """Decode and keep everything that has arrived (call with ``cond`` held); always
        False, for ``cond.wait_for``."""
        for kind, now, data in self.arrivals.take():
            self._readers[kind](data, now)
        return False

    def lost(self, sender: int, step: int) -> bool:
        """True if the link from ``sender`` (ID) loses its message used in period ``step``."""
        p = self._pos[sender]
        return self._loss[p] > 0.0 and not delivered(self.seed, p, self.me, step, self._loss[p])

    def _est(self, data: bytes, now: float) -> None:
        msg = self.inbox.offer(data)
        if msg is None:
            return
        self.history[msg.sender][msg.step] = msg
        if not self.lost(msg.sender, msg.step + 1):
            self.heard_at[msg.sender] = max(self.heard_at[msg.sender], now)
        if np.isfinite(msg.sent):
            self.latency.append(now - msg.sent)

    def _meas(self, data: bytes, now: float) -> None:
        try:
            step, pos, sent, near = decode_measurement(data, self.design.dim, self._ids,
                                                       self.verifier)
        except WireError as exc:
            drop(self.inbox.dropped, f"measurement_{exc.reason}", "measurement", exc)
            return
        self.meas.setdefault(step, (pos, sent))
        self.meas_heard = step
        self.meas_at = time.time()
        if near is not None:
            self.near.setdefault(step, near)

    def _start(self, data: bytes, now: float) -> None:
        """The plant's start signal (:mod:`~swarmftc.runtime.control`): taken once, if it
        is authentic, fresh and carries this robot's nonce."""
        msg = self._starts.offer(data, "plant")
        if msg is None or self.start is not None:
            return
        mine = msg["nonces"].get(str(self.id))
        if mine is not None and mine != self.nonce:   # the team started with another process
            self.restarted = True                      # of this robot: it stays out
        if mine != self.nonce:
            drop(self.inbox.dropped, "control_not_for_me", "start message",
                 WireError("not_for_me", f"no nonce of robot {self.id}'s"))
            return
        self.start = msg

    def prune(self, s: int) -> None:
        """Forget what is older than step ``s - 2``, except the latest of each kind."""
        for hist in [*self.history.values(), self.meas, self.near]:
            if hist:
                newest = max(hist)
                for old in [t for t in hist if t < s - 2 and t != newest]:
                    del hist[old]


class _Planner:
    """Prepares, on a thread of its own, the plan of the roster that the scheduled resizes
    will leave (:meth:`TeamDesign.plan`) and the switch to it at the first scheduled step
    (:meth:`TeamDesign.switch`): a roster's thresholds take tens of ms, which in the loop
    would stall that period and, on a loaded machine, hundreds of ms after it. The resize
    itself then finds both ready (or waits for them); a switch agreed at another step
    finds its parts that do not depend on the step ready (the paper's team: the resize's
    period took 11.5-12.7 ms of CPU with the plan prepared and the switch not, against
    0.08 ms a period, and the next three started 6-23 ms late)."""

    def __init__(self, design: TeamDesign):
        from concurrent.futures import ThreadPoolExecutor

        self.design = design
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="planner")
        self._asked: set[frozenset[int]] = set()

    def ahead(self, node: RobotNode) -> None:
        """Start on the roster left once every isolation now pending is resized."""
        pending = np.flatnonzero((node.resize_at >= 0) | (node.decide_at >= 0))
        roster = node.excluded | {int(l) for l in pending}
        if len(pending) and roster not in self._asked:
            self._asked.add(roster)
            due = node.resize_at[node.resize_at >= 0]
            self._pool.submit(self._prepare, node.excluded, roster,
                              int(due.min()) if len(due) else None)

    def _prepare(self, before: frozenset[int], roster: frozenset[int],
                 step: int | None) -> None:
        """The plan of ``roster`` and the switch to it from ``before`` at ``step``; what
        fails here is logged and left to the loop, which derives it again (and raises)."""
        try:
            self.design.plan(roster)
            if step is not None:
                self.design.switch(before, roster, step)
        except Exception as exc:   # (the future is never read: logged, not dropped)
            gone = sorted(self.design.ids[p] for p in roster)
            log.warning("planner: the roster without robots %s was not prepared (%s: %s); "
                        "the loop derives it at the resize", gone, type(exc).__name__, exc)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


class _Logs:
    """Per-step logs of one robot (what ``assemble`` reads back), kept as they happen in a
    live record in ``out_dir`` unless it is None (:mod:`~swarmftc.runtime.robot_record`)."""

    def __init__(self, design: TeamDesign, clock: str = "lockstep",
                 out_dir: str | Path | None = None, robot_id: int = 0):
        total, m, dim = design.n_steps + 1, design.m, design.dim
        self.live = None if out_dir is None else live_paths(out_dir, robot_id)
        try:
            self.rows = new_steps(total, m, dim, None if self.live is None else self.live[0])
        except OSError as exc:   # (a full disk): run on, the log only at the end
            log.warning("robot %d: no live record (%s); its log is written at the end only",
                        robot_id, exc)
            self.live = None
            self.rows = new_steps(total, m, dim, None)
        self._json = None if self.live is None else LiveJSON(self.live[1])
        rows = self.rows   # views of the record's fields:
        self.r_norm, self.mu, self.estimate = rows["r_norm"], rows["mu"], rows["estimate"]
        self.stat, self.stat_limit = rows["statistic"], rows["statistic_limit"]
        self.command = rows["command"]
        self.age = rows["age"]              # s from sending to use, by sender position
        self.meas_age = rows["meas_age"]    # s from sending to use, measurement
        self.meas_used = rows["meas_used"]  # m: the position a period used
        self.meas_step = rows["meas_step"]  # the step it was measured at
        self.lag = rows["lag"]       # realtime: s from a period's slot to its start
        self.cpu = rows["cpu_period"]   # main-thread CPU s per period: read, step, send
        self.events: list[tuple[int, int, int, int]] = []
        self.resizes: list[tuple[int, int, int]] = []
        self.late = 0      # lock-step periods run without every message
        self.missed = 0    # realtime periods that ended after their deadline
        self.undecided = 0  # realtime periods without FDI decisions (late or stale inputs)
        self.gave_up = ""   # why the robot stopped before the end ("": it did not)
        self.clock = clock   # the run's clock, named in the log
        self.scenario_json = design.scenario.model_dump_json()
        self.sources = None   # (node, box, cpu0, wall0), once the robot runs

    def small(self) -> dict:
        """The log's fields that are not per step (JSON types)."""
        node, box, cpu0, wall0 = self.sources
        return {"events": self.events, "resizes": self.resizes, "late": self.late,
                "missed": self.missed, "avoidance": node.avoidance.tolist(),
                "undecided": self.undecided, "dropped": json.dumps(dict(box.inbox.dropped)),
                "gaps": json.dumps({str(j): n for j, n in box.inbox.gaps.items()}),
                "cpu": time.process_time() - cpu0, "wall": time.time() - wall0,
                "gave_up": self.gave_up, "t0": box.start["t0"] if box.start else math.nan,
                "clock": self.clock, "scenario_json": self.scenario_json}

    def flush(self, urgent: bool = False) -> None:
        """Rewrite the live JSON (now if ``urgent``: an event or resize was logged)."""
        if self._json is not None and self.sources is not None:
            self._json.write(self.small, urgent)   # built only when a write is due

    def remove_live(self) -> None:
        """The log is written: the live record goes."""
        if self.live is not None:
            del self.r_norm, self.mu, self.estimate, self.command, self.age, self.meas_age
            del self.stat, self.stat_limit
            del self.meas_used, self.meas_step, self.lag, self.cpu
            self.rows = np.array(self.rows)   # off the file
            for path in self.live:
                path.unlink(missing_ok=True)
            self.live = self._json = None


def run_robot(scenario_path: str, robot_id: int, listen: list[str], connect: list[str],
              out_dir: str, peers: int, timeout: float = 10.0, keys: str | None = None,
              crash_at: int | None = None, clock: str = "lockstep",
              mode: str = "peer") -> None:
    """Run one robot to the end of the scenario (``mode``: its Zenoh mode, ``"peer"`` or
    ``"client"`` of a router; ``peers``: how many peers, or routers, to wait for). An
    in-neighbour that sends nothing for
    ``runtime.silence_timeout`` s is excluded as ``"silent"`` (the exclusion then travels to
    every robot with the rosters). ``crash_at``: die at that step (tests)."""
    if clock not in CLOCKS:
        raise ValueError(f"clock {clock!r}: one of {CLOCKS}")
    check_endpoints(listen, connect)   # before the compile and the wait
    writable_dir(out_dir)
    sc = load_scenario(scenario_path)
    design = TeamDesign(sc)
    if robot_id not in design.ids:
        raise ScenarioError("<command line>", "--id", robot_id,
                            f"one of {scenario_path}'s robot IDs {list(design.ids)}")
    node = RobotNode(design, robot_id)
    team = sc.name
    signer = verifier = None
    if keys is not None:
        signer, verifier = load_credentials(keys, member(robot_id))
    readers = sorted({member(i) for j, i in design.topology.edges if j == robot_id})
    box = _Mailbox(design, node, Inbox(team, design.dim, design.ids, node.in_neighbours,
                                       verifier), verifier, polled=clock == "realtime")
    for path in recover_logs(out_dir, robot_id):   # an earlier process's, killed
        log.warning("robot %d: recovered the log of an earlier process: %s", robot_id, path)
    logs = _Logs(design, clock, out_dir, robot_id)
    planner = _Planner(design) if clock == "realtime" else None
    if planner is not None:
        sys.setswitchinterval(0.0005)  # the loop waits at most this for the planner's GIL
    load_kernels(design, robot_id)   # now, not in the first period
    if planner is not None:   # what the planner would derive at a first isolation
        design.prepare_transitions(PREPARE_BUDGET)
    cpu0, wall0 = time.process_time(), time.time()
    logs.sources = (node, box, cpu0, wall0)
    try:
        session = open_session(listen, connect, mode)
    except GaveUp as exc:   # no router: the log first, as below
        logs.gave_up = f"robot {robot_id}: {exc}"
        raise GaveUp(f"{logs.gave_up}; log written to {_save(out_dir, logs, robot_id, box)}"
                     ) from None
    try:
        subs = [box.subscribe(session, key(team, "est", j), "est") for j in node.in_neighbours]
        subs.append(box.subscribe(session, key(team, "meas", robot_id), "meas"))
        subs.append(box.subscribe(session, key(team, "ctl", "start"), "start"))
        pub_est = publisher(session, key(team, "est", robot_id))
        pub_cmd = publisher(session, key(team, "cmd", robot_id))
        ready = session.declare_publisher(key(team, "ctl", "ready", robot_id))
        wait_for_peers(session, peers, 60.0, mode)
        _wait_for_start(box, ready, team, robot_id, signer)
        pub_est.put(encode_estimate(node.message(-1), team, design.dt, signer=signer,
                                    wall=time.time(), to=readers),
                    timestamp_instrumentation=stamped())

        def period(s: int, z: np.ndarray, inbox: dict, measured: int, decide: bool = True,
                   near: dict | None = None) -> None:
            if crash_at is not None and s == crash_at:
                os._exit(3)  # a crash: no goodbye, no log
            c0 = time.thread_time()
            out = node.step(s, z, inbox, decide, proximity=near)
            c1 = time.thread_time()
            pub_est.put(encode_estimate(out.message, team, design.dt, signer=signer,
                                        wall=time.time(), to=readers),
                        timestamp_instrumentation=stamped())
            box.commands[s] = sign_json({"step": s, "sender": robot_id,
                                         "u": out.command.tolist()}, signer, PLANT)
            pub_cmd.put(box.commands[s])
            logs.cpu[s, 1:] = c1 - c0, time.thread_time() - c1
            logs.r_norm[s], logs.mu[s] = out.residual_norm, out.threshold
            logs.stat[s], logs.stat_limit[s] = out.statistic, out.statistic_limit
            logs.estimate[s], logs.command[s] = out.estimate, out.command
            pos, me = design.topology.position, node.col
            logs.events += [(s, me, pos(l), 0) for l in out.isolated]
            logs.events += [(s, me, pos(l), 1) for l in out.recovered]
            logs.resizes += [(s, me, pos(l)) for l in out.resized]
            logs.meas_used[s], logs.meas_step[s] = z, measured   # last: the row is written
            logs.flush(urgent=bool(out.isolated or out.recovered or out.resized))
            if (out.isolated or out.adopted) and planner is not None:
                planner.ahead(node)

        def resend(first: int, last: int) -> None:   # the commands of steps first..last-1
            for q in range(first, last):
                if q in box.commands:
                    pub_cmd.put(box.commands[q])

        if clock == "lockstep":
            _lockstep(design, node, box, logs, period, timeout)
        else:
            _realtime(design, node, box, logs, period, float(box.start["t0"]), timeout,
                      resend)
        _save(out_dir, logs, robot_id, box)
        for sub in subs:
            sub.undeclare()
    except (TimeoutError, GaveUp) as exc:   # the log first, then one line and exit status 4
        why = str(exc) if str(exc).startswith("robot ") else f"robot {robot_id}: {exc}"
        logs.gave_up = why
        path = _save(out_dir, logs, robot_id, box)
        raise GaveUp(f"{why}; log written to {path}") from None
    finally:
        if planner is not None:
            planner.close()
        session.close()


def load_kernels(design: TeamDesign, robot_id: int) -> None:
    """One throwaway period of a :class:`~swarmftc.robot.RobotNode`: its compiled kernels
    loaded, or compiled into numba's cache on a fresh install (about 30 s on a 2-core
    machine: ``swarmftc launch`` does it once before it starts the robots, which then load
    them; five robots compiling at once on two cores took longer than the plant waits),
    and those of a roster switch (:func:`~swarmftc.core.errordynamics.warm_switch_kernels`:
    compiled at the first resize, they stalled every robot for seconds of a realtime run,
    which then excluded healthy robots as silent)."""
    from ..core.errordynamics import warm_switch_kernels

    RobotNode(design, robot_id).step(0, np.zeros(design.dim), {})
    warm_switch_kernels()


def _wait_for_start(box: _Mailbox, ready, team: str, robot_id: int, signer) -> None:
    """Announce this robot ready (with its nonce) every 0.1 s until the plant's start
    signal for it arrives; gives up after :data:`START_TIMEOUT` s."""
    end = time.monotonic() + START_TIMEOUT
    with box.cond:
        while box.start is None:
            if box.restarted:
                raise GaveUp(f"robot {robot_id}: the team started with an earlier process "
                             "of this robot; a restarted robot stays out of the run (its "
                             "teammates exclude it as silent)")
            if time.monotonic() > end:
                raise GaveUp(f"robot {robot_id}: no start signal from the plant in "
                             f"{START_TIMEOUT:g} s (refused: {dict(box.inbox.dropped)})")
            ready.put(encode_control("ready", team, robot_id, {"nonce": box.nonce}, signer,
                                     PLANT))
            box.cond.wait(0.1)
            box.take()


def _save(out_dir: str, logs: _Logs, robot_id: int, box: _Mailbox) -> Path:
    """Write the robot's log (module docstring), also when it gives up, and remove its
    live record; returns its path. A process that ran no period never overwrites another's
    log (a restarted robot's earlier process may have left one): it writes
    ``robot-<id>.gave-up-<pid>.npz``."""
    path = Path(out_dir) / f"robot-{robot_id}.npz"
    if path.exists() and (logs.meas_step < 0).all():
        path = path.with_name(f"robot-{robot_id}.gave-up-{os.getpid()}.npz")
    np.savez(path, **{name: logs.rows[name] for name in STEP_FIELDS},
             latency=np.array(box.latency),
             max_rss=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
             **npz_fields(logs.small()))
    logs.remove_live()
    return path


def _exclude_silent(design, node, logs: _Logs, s: int, quiet: list[int]) -> None:
    silence = design.scenario.runtime.silence_timeout
    for j in quiet:  # nothing from j for silence_timeout: it is out
        if node.exclude(j, s, "silent"):
            log.warning("robot %d: robot %d silent for %.2f s at step %d: excluded",
                        node.id, j, silence, s)
            logs.resizes.append((s, node.col, design.topology.position(j)))
            logs.flush(urgent=True)


def _lockstep(design, node, box: _Mailbox, logs: _Logs, period, timeout: float) -> None:
    pos = design.topology.position
    silence = design.scenario.runtime.silence_timeout
    for s in range(design.n_steps + 1):
        deadline = time.monotonic() + timeout
        with box.cond:
            quiet_since = time.monotonic()
            while True:
                box.take()
                heard = [j for j in node.in_neighbours if node.track[pos(j)]]
                have = s in box.meas and all((s - 1) in box.history[j] for j in heard)
                if have:
                    break
                now = time.monotonic()
                if s in box.meas and now - quiet_since > silence:
                    quiet = [j for j in heard if (s - 1) not in box.history[j]]
                    _exclude_silent(design, node, logs, s, quiet)
                    continue
                if now > deadline:
                    break
                box.cond.wait(min(0.05, max(0.0, deadline - now)))
            if s not in box.meas:
                raise TimeoutError(f"robot {node.id}: no measurement for step {s}")
            if not have:
                logs.late += 1
            inbox = {}
            for j in heard:
                hist = box.history[j]
                got = hist.get(s - 1) or (hist[max(hist)] if hist else None)
                if got is not None and not box.lost(j, s):
                    inbox[j] = got
            box.prune(s)
            z = box.meas.pop(s)[0]
            near = box.near.pop(s, None)
        period(s, z, inbox, s, near=near)


def _inputs_here(box: _Mailbox, senders: list[int], s: int, used: int | None) -> bool:
    """True if period ``s`` has the message of period ``s - 1`` of each of ``senders``
    and, unless ``used`` is None, a measurement of step ``s - 1`` or later that is newer
    than the one of step ``used`` (the last one a period used)."""
    newest = max(box.meas, default=-1)
    return ((used is None or newest >= max(s - 1, used + 1))
            and all(s - 1 in box.history[j] for j in senders))


def _silent(box: _Mailbox, heard: list[int], now: float, silence: float,
            on_time: bool) -> list[int]:
    """The in-neighbours among ``heard`` that nothing came from for ``silence`` s, judged
    only by a robot whose own receiving works: it is on time, or other inputs (the plant's
    measurements, other in-neighbours) still arrive, within :data:`WAIT_QUIET` s (a team
    behind its clock, paced by its messages, is never on time; a robot that was itself
    stopped, or cut off, hears nobody and judges nobody)."""
    quiet = [j for j in heard if now - box.heard_at[j] > silence]
    if not quiet or on_time:
        return quiet
    recent = max([box.meas_at, *(box.heard_at[q] for q in heard if q not in quiet)])
    return quiet if now - recent < WAIT_QUIET else []


def _realtime(design, node, box: _Mailbox, logs: _Logs, period, t0: float,
              timeout: float, resend) -> None:
    pos, dt = design.topology.position, design.dt
    silence = design.scenario.runtime.silence_timeout
    last_meas = None
    fresh_run = REALTIME_SETTLE + 1   # the start is on time by construction
    max_debt = round(SETTLE_MAX / dt)
    # fresh periods still owed for the stale ones before (SETTLE_PER_STALE each); at the
    # start all of SETTLE_MAX: every process starts at once, and the estimates move fastest
    debt = max_debt
    on_time_run = REALTIME_SETTLE + 1  # consecutive periods that started on time
    u_before = {0: node.U.copy()}   # U before step q: what the plant's step-q position has
    near = None   # the latest proximity reading
    used = -1   # the step of the last measurement a period used
    behind = 0  # periods with stale inputs so far
    resent = -math.inf   # wall time commands were last re-sent
    heard_step, heard_since = None, t0   # the plant's last measurement step, and since when
    with box.cond:
        box.heard_at = dict.fromkeys(node.in_neighbours, t0)
    for s in range(design.n_steps + 1):
        slot = t0 + (s + REALTIME_PHASE) * dt
        delay = slot - time.time()
        if delay > 0:
            time.sleep(delay)
        now = time.time()
        c0 = time.thread_time()
        with box.cond:
            box.take()
            if last_meas is None:  # the first measurement may still be on its way
                end = time.time() + timeout
                while not box.meas and time.time() < end:
                    box.cond.wait(0.001)
                    box.take()
            heard = [j for j in node.in_neighbours if node.track[pos(j)]]
            # inputs not all here yet: wait for them, up to REALTIME_WAIT periods past the
            # slot or, if the period starts late, past its start (an overloaded team then
            # paces itself by its messages, as in lock-step, and its periods keep deciding;
            # the plant moves each robot by its own steps)
            # (only for senders heard lately: one that went quiet is not waited for, so
            # that its silence is judged by a robot on time)
            wait_until = max(slot, now) + REALTIME_WAIT * dt
            if last_meas is not None:
                awake = [j for j in heard if now - box.heard_at[j] < WAIT_QUIET]
                plant_awake = now - last_meas[1] < WAIT_QUIET
                while (not _inputs_here(box, awake, s, used if plant_awake else None)
                       and time.time() < wait_until):
                    time.sleep(POLL)   # polled subscriptions: nothing notifies cond
                    box.take()
            if box.meas:
                newest = max(box.meas)
                last_meas = (*box.meas[newest], newest)
                near = box.near.get(newest, near)
            on_time_run = on_time_run + 1 if now - slot < dt / 2 else 0
            now = time.time()
            quiet = _silent(box, heard, now, silence, on_time_run > REALTIME_SETTLE)
            inbox, late = {}, set()
            for j in heard:
                hist = box.history[j]
                if s - 1 in hist:   # on time: the link model decides if it is delivered
                    if not box.lost(j, s):
                        inbox[j] = hist[s - 1]
                    continue
                late.add(j)   # not here yet: lost for this period, which decides nothing
            box.prune(s)
        # the plant acknowledges commands by the step of its measurements: one that stays
        # far behind (a restarted plant resuming from its checkpoint waits for commands
        # it never got) gets the commands since again, RESEND_MAX at a time
        if box.meas_heard != heard_step:
            heard_step, heard_since = box.meas_heard, now
        if (heard_step is not None and heard_step < s - RESEND_BEHIND
                and now - max(heard_since, resent) > RESEND_EVERY):
            first = max(heard_step, s - KEEP_COMMANDS)
            resend(first, min(s, first + RESEND_MAX))
            resent = now
        if s % KEEP_COMMANDS == 0:
            for q in [q for q in box.commands if q < s - KEEP_COMMANDS]:
                del box.commands[q]
        if quiet:
            _exclude_silent(design, node, logs, s, quiet)
            inbox = {j: msg for j, msg in inbox.items() if j not in quiet}
        if last_meas is None:
            raise TimeoutError(f"robot {node.id}: no measurement in {timeout} s")
        # residuals of a period using stale data would mostly measure the staleness: such
        # periods, and the next few, update the estimates but decide nothing
        # (a period without a new measurement has no measurement term: its own residual
        # is not the one the thresholds are for)
        fresh = last_meas[2] >= s - 1 and last_meas[2] != used and not late.difference(quiet)
        if fresh:
            fresh_run, debt = fresh_run + 1, max(0, debt - 1)
        else:   # the more periods were stale, the longer the estimates take to recover
            fresh_run, debt = 0, min(debt + SETTLE_PER_STALE, max_debt)
        decide = fresh_run > REALTIME_SETTLE and debt == 0
        logs.undecided += not decide
        behind += not fresh   # the initial error decays only in periods with full inputs
        if behind and s - behind < node.plan.decay.end:
            node.hold_thresholds(s - behind, s)
        for j, msg in inbox.items():
            logs.age[s, pos(j)] = now - msg.sent
        logs.meas_age[s], logs.lag[s] = now - last_meas[1], now - slot
        z, k = last_meas[0], last_meas[2]
        logs.cpu[s, 0] = time.thread_time() - c0
        if k == used:   # no new measurement: none this period (its noise is used once)
            z = np.full(design.dim, np.nan)
        elif k < s:  # a measurement of an older step: advanced by this robot's commands since
            z = z + node.U - u_before[k]
        used = k
        period(s, z, inbox, k, decide, near)
        u_before[s + 1] = node.U.copy()
        for old in [q for q in u_before if q < k - 2]:
            del u_before[old]
        if time.time() > slot + dt:
            logs.missed += 1
