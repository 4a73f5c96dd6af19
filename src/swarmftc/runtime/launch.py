"""``swarmftc launch``: a plant process and one robot process per robot on this machine,
connected peer to peer over Zenoh on loopback (every process listens on its own port and
connects to all the others), run to the end, then assembled into a :class:`Result`."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import numpy as np

from ..design import TeamDesign
from ..errors import SwarmFTCError
from ..scenario import load_scenario
from ..sim.recorder import Recorder
from ..sim.result import Result


class RuntimeFailure(SwarmFTCError):
    """A runtime process failed (its exit code and the end of its output are given)."""


def _free_ports(count: int) -> list[int]:
    socks = [socket.socket() for _ in range(count)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def launch(scenario_path: str | Path, out: str | Path, clock: str = "lockstep",
           timeout: float = 600.0) -> Result:
    if clock != "lockstep":
        raise RuntimeFailure(f"--clock {clock!r}: only 'lockstep' exists so far")
    scenario_path = str(Path(scenario_path).resolve())
    sc = load_scenario(scenario_path)
    design = TeamDesign(sc)
    work = Path(out) / "runtime"
    work.mkdir(parents=True, exist_ok=True)
    ids = list(design.ids)
    ports = _free_ports(len(ids) + 1)
    eps = [f"tcp/127.0.0.1:{p}" for p in ports]
    base = [sys.executable, "-m", "swarmftc.cli"]
    peers = str(len(ids))
    def connect(own: str) -> list[str]:
        return [arg for e in eps if e != own for arg in ("--connect", e)]

    cmds = [[*base, "plant", "--scenario", scenario_path, "--listen", eps[0], *connect(eps[0]),
             "--out", str(work), "--peers", peers]]
    for k, rid in enumerate(ids, start=1):
        cmds.append([*base, "robot", "--scenario", scenario_path, "--id", str(rid),
                     "--listen", eps[k], *connect(eps[k]), "--out", str(work),
                     "--peers", peers])
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
             for c in cmds]
    try:
        for p, c in zip(procs, cmds):
            output, _ = p.communicate(timeout=timeout)
            if p.returncode != 0:
                tail = output.decode(errors="replace")[-2000:]
                raise RuntimeFailure(f"{c[3]} process exited with {p.returncode}: {tail}")
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    return assemble(design, work)


def assemble(design: TeamDesign, work: Path) -> Result:
    """A Result from the plant's and every robot's logs."""
    plant = np.load(work / "plant.npz")
    m, n = design.m, design.dim
    rec = Recorder(design.n_steps, 1, m, n, estimates=True)
    rec.x[:], rec.u[:] = plant["x"], plant["u"]
    events, resizes = [], []
    for p, rid in enumerate(design.ids):
        log = np.load(work / f"robot-{rid}.npz")
        rec.r_norm[:, p], rec.mu[:, p], rec.xh[:, p] = log["r_norm"], log["mu"], log["estimate"]
        err = np.linalg.norm(log["estimate"] - plant["x"], axis=2)
        rec.est_err[:, p] = np.nanmax(err, axis=1)
        events += [tuple(e) for e in log["events"].tolist()]
        resizes += [tuple(r) for r in log["resizes"].tolist()]
    events.sort(key=lambda e: (e[0], e[3], e[1], e[2]))
    resizes.sort()
    return Result.from_run(design, rec, events, resizes, backend="zenoh-lockstep")
