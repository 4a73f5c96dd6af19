"""The robots' physics as a process: measurements out, commands in, one step at a time."""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np

from ..core.observer import apply_input
from ..design import TeamDesign
from ..scenario import load_scenario
from ..sim.plant import PlantInputs
from .auth import Signer, Verifier
from .transport import key, open_json, open_session, sign_json, wait_for_peers
from .wire import WireError

log = logging.getLogger(__name__)


def run_plant(scenario_path: str, listen: list[str], connect: list[str], out_dir: str,
              peers: int, timeout: float = 2.0, keys: str | None = None) -> None:
    """Run the plant. A robot whose command has not come within ``timeout`` s applies
    nothing, and the plant stops waiting for it until it speaks again."""
    sc = load_scenario(scenario_path)
    d = TeamDesign(sc)
    team, m, n = sc.name, d.m, d.dim
    inputs = PlantInputs(d)
    x = inputs.x0.copy()
    signer = verifier = None
    if keys is not None:
        signer = Signer(Path(keys) / "plant.key")
        verifier = Verifier(Path(keys) / "team-public.json")
    cond = threading.Condition()
    cmds: dict[int, dict[int, np.ndarray]] = {}
    ready: set[int] = set()
    dropped: Counter[str] = Counter()

    def on_cmd(sample):
        try:
            claimed = int(str(sample.key_expr).rsplit("/", 1)[-1])
            msg = open_json(sample.payload.to_bytes(), verifier, f"robot-{claimed}")
            u = np.asarray(msg["u"], float)
            if msg["sender"] != claimed or u.shape != (n,) or not np.all(np.isfinite(u)):
                raise WireError("malformed", f"command {msg!r}")
            step = int(msg["step"])
        except (WireError, ValueError, KeyError, TypeError) as exc:
            dropped[exc.reason if isinstance(exc, WireError) else "malformed"] += 1
            log.warning("dropped command: %s", exc)
            return
        with cond:
            cmds.setdefault(step, {}).setdefault(claimed, u)
            cond.notify_all()

    def on_ready(sample):
        with cond:
            ready.add(int(str(sample.key_expr).rsplit("/", 1)[-1]))
            cond.notify_all()

    session = open_session(listen, connect)
    try:
        subs = [session.declare_subscriber(key(team, "cmd", "*"), on_cmd),
                session.declare_subscriber(key(team, "ctl", "ready", "*"), on_ready)]
        pubs = {rid: session.declare_publisher(key(team, "meas", rid)) for rid in d.ids}
        start = session.declare_publisher(key(team, "ctl", "start"))
        wait_for_peers(session, peers, 60.0)
        with cond:
            cond.wait_for(lambda: len(ready) == m, timeout=60.0)
        start.put(b"1")
        time.sleep(0.2)  # let every robot's initial estimate reach its neighbours
        total = d.n_steps + 1
        xs, us = np.zeros((total, m, n)), np.zeros((total, m, n))
        missing = 0
        dead: set[int] = set()  # robots that sent nothing for a whole timeout
        for s, noise, gain, bias in inputs.steps():
            meas = x + noise
            for p, rid in enumerate(d.ids):
                pubs[rid].put(sign_json({"step": s, "pos": meas[p].tolist()}, signer))
            with cond:
                alive = [r for r in d.ids if r not in dead]
                cond.wait_for(lambda s=s, alive=alive: all(r in cmds.get(s, {})
                                                            for r in alive),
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
            apply_input(x, u, gain, bias, d.dt)
        np.savez(Path(out_dir) / "plant.npz", x=xs, u=us, missing=missing,
                 dropped=json.dumps(dict(dropped)))
        for sub in subs:
            sub.undeclare()
    finally:
        session.close()
