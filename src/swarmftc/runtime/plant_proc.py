"""The robots' physics as a process: measurements out, commands in, one step at a time."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np

from ..core.observer import apply_input
from ..design import TeamDesign
from ..scenario import load_scenario
from ..sim.plant import CHUNK, PlantInputs
from .transport import encode_json, key, open_session, wait_for_peers


def run_plant(scenario_path: str, listen: list[str], connect: list[str], out_dir: str,
              peers: int, timeout: float = 10.0) -> None:
    sc = load_scenario(scenario_path)
    d = TeamDesign(sc)
    team, m, n = sc.name, d.m, d.dim
    inputs = PlantInputs(d)
    x = inputs.x0.copy()
    cond = threading.Condition()
    cmds: dict[int, dict[int, np.ndarray]] = {}
    ready: set[int] = set()

    def on_cmd(sample):
        msg = json.loads(sample.payload.to_bytes())
        with cond:
            cmds.setdefault(msg["step"], {})[msg["sender"]] = np.asarray(msg["u"], float)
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
        for first in range(0, total, CHUNK):
            count = min(CHUNK, total - first)
            noise, gain, bias = inputs.chunk(first, count)
            for j in range(count):
                s = first + j
                meas = x + noise[j]
                for p, rid in enumerate(d.ids):
                    pubs[rid].put(encode_json({"step": s, "pos": meas[p].tolist()}))
                with cond:
                    cond.wait_for(lambda s=s: len(cmds.get(s, {})) == m, timeout=timeout)
                    got = cmds.pop(s, {})
                u = np.zeros((m, n))
                for p, rid in enumerate(d.ids):
                    if rid in got:
                        u[p] = got[rid]
                    else:
                        missing += 1   # a silent robot applies nothing
                xs[s], us[s] = x, u
                apply_input(x, u, gain[j], bias[j], d.dt)
        np.savez(Path(out_dir) / "plant.npz", x=xs, u=us, missing=missing)
        for sub in subs:
            sub.undeclare()
    finally:
        session.close()
