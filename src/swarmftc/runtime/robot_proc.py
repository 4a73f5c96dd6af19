"""One robot as a process: a :class:`~swarmftc.robot.RobotNode` plus the Zenoh transport.

Lock-step clock: period ``s`` runs when the plant's measurement of step ``s`` and each heard
in-neighbour's estimate of step ``s-1`` have arrived (or after ``timeout``, with the latest
it has); it then publishes its estimate and its command. At the end it writes its log.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from pathlib import Path

import numpy as np

from ..design import TeamDesign
from ..robot import RobotNode
from ..scenario import load_scenario
from .auth import Signer, Verifier
from .transport import key, open_json, open_session, sign_json, wait_for_peers
from .wire import Inbox, WireError, encode_estimate

log = logging.getLogger(__name__)


def run_robot(scenario_path: str, robot_id: int, listen: list[str], connect: list[str],
              out_dir: str, peers: int, timeout: float = 10.0, keys: str | None = None,
              crash_at: int | None = None) -> None:
    """Run one robot to the end of the scenario. An in-neighbour that sends nothing for
    ``runtime.silence_timeout`` s is excluded as ``"silent"`` (the exclusion then travels to
    every robot with the rosters). ``crash_at``: die at that step (tests)."""
    sc = load_scenario(scenario_path)
    design = TeamDesign(sc)
    node = RobotNode(design, robot_id)
    team, dim, m = sc.name, design.dim, design.m
    signer = verifier = None
    if keys is not None:
        signer = Signer(Path(keys) / f"robot-{robot_id}.key")
        verifier = Verifier(Path(keys) / "team-public.json")
    inbox = Inbox(team, dim, design.ids, node.in_neighbours, verifier)
    cond = threading.Condition()
    meas: dict[int, np.ndarray] = {}
    history: dict[int, dict[int, object]] = {j: {} for j in node.in_neighbours}
    started = threading.Event()
    late = 0

    def on_est(sample):
        msg = inbox.offer(sample.payload.to_bytes())
        if msg is not None:
            with cond:
                history[msg.sender][msg.step] = msg
                cond.notify_all()

    def on_meas(sample):
        try:
            d = open_json(sample.payload.to_bytes(), verifier, "plant")
            step, pos = int(d["step"]), np.asarray(d["pos"], float)
            if pos.shape != (dim,) or not np.all(np.isfinite(pos)):
                raise WireError("malformed", f"measurement {d['pos']!r}")
        except (WireError, ValueError, KeyError, TypeError) as exc:
            reason = exc.reason if isinstance(exc, WireError) else "malformed"
            inbox.dropped[f"measurement_{reason}"] += 1
            log.warning("dropped measurement: %s", exc)
            return
        with cond:
            if step not in meas:
                meas[step] = pos
            cond.notify_all()

    session = open_session(listen, connect)
    try:
        subs = [session.declare_subscriber(key(team, "est", j), on_est)
                for j in node.in_neighbours]
        subs.append(session.declare_subscriber(key(team, "meas", robot_id), on_meas))
        subs.append(session.declare_subscriber(key(team, "ctl", "start"),
                                               lambda s: started.set()))
        pub_est = session.declare_publisher(key(team, "est", robot_id))
        pub_cmd = session.declare_publisher(key(team, "cmd", robot_id))
        ready = session.declare_publisher(key(team, "ctl", "ready", robot_id))
        wait_for_peers(session, peers, 60.0)
        while not started.wait(0.1):
            ready.put(b"1")
        pub_est.put(encode_estimate(node.message(-1), team, design.dt, signer=signer))
        total = design.n_steps + 1
        logs = {"r_norm": np.full((total, m), np.nan), "mu": np.full((total, m), np.nan),
                "estimate": np.full((total, m, dim), np.nan), "command": np.zeros((total, dim))}
        events: list[tuple[int, int, int, int]] = []
        resizes: list[tuple[int, int, int]] = []
        silent_resizes = resizes
        pos = design.topology.position
        silence = sc.runtime.silence_timeout
        for s in range(total):
            if crash_at is not None and s == crash_at:
                os._exit(3)  # a crash: no goodbye, no log
            deadline = time.monotonic() + timeout
            with cond:
                quiet_since = time.monotonic()
                while True:
                    heard = [j for j in node.in_neighbours if node.track[pos(j)]]
                    have = s in meas and all((s - 1) in history[j] for j in heard)
                    if have:
                        break
                    now = time.monotonic()
                    if s in meas and now - quiet_since > silence:
                        for j in heard:  # nothing from j for silence_timeout: it is out
                            if (s - 1) not in history[j] and node.exclude(j, s, "silent"):
                                log.warning("robot %d: robot %d silent for %.2f s at step %d:"
                                            " excluded", robot_id, j, silence, s)
                                silent_resizes.append((s, pos(robot_id), pos(j)))
                        continue
                    if now > deadline:
                        break
                    cond.wait(min(0.05, max(0.0, deadline - now)))
                if s not in meas:
                    raise TimeoutError(f"robot {robot_id}: no measurement for step {s}")
                if not have:
                    late += 1
                box = {}
                for j in heard:
                    got = history[j].get(s - 1) or (history[j][max(history[j])]
                                                     if history[j] else None)
                    if got is not None:
                        box[j] = got
                    for old in [t for t in history[j] if t < s - 2]:
                        del history[j][old]
                z = meas.pop(s)
            out = node.step(s, z, box)
            pub_est.put(encode_estimate(out.message, team, design.dt, signer=signer))
            pub_cmd.put(sign_json({"step": s, "sender": robot_id, "u": out.command.tolist()},
                                  signer))
            logs["r_norm"][s], logs["mu"][s] = out.residual_norm, out.threshold
            logs["estimate"][s], logs["command"][s] = out.estimate, out.command
            me = design.topology.position(robot_id)
            events += [(s, me, pos(l), 0) for l in out.isolated]
            events += [(s, me, pos(l), 1) for l in out.recovered]
            resizes += [(s, me, pos(l)) for l in out.resized]
        np.savez(Path(out_dir) / f"robot-{robot_id}.npz", **logs,
                 events=np.array(events, dtype=np.int64).reshape(-1, 4),
                 resizes=np.array(resizes, dtype=np.int64).reshape(-1, 3),
                 late=late, dropped=json.dumps(dict(inbox.dropped)))
        for sub in subs:
            sub.undeclare()
    finally:
        session.close()
