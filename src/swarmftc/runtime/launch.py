"""``swarmftc launch``: a plant process and one robot process per robot on this machine,
over Zenoh on loopback, run to the end, then assembled into a :class:`Result`.

Two topologies: ``"mesh"`` (peers: every process listens on its own port and connects to
all the others) and ``"router"`` (one ``swarmftc router`` process; the plant and the robots
are its clients, each with one connection)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

from ..design import TeamDesign
from ..errors import SwarmFTCError
from ..scenario import load_scenario
from ..sim.result import Result
from .auth import SCHEMES
from .robot_proc import CLOCKS, load_kernels


class RuntimeFailure(SwarmFTCError):
    """A runtime process failed (its exit code and the end of its output are given)."""


def check_plant_clock(design, clock: str) -> None:
    """The realtime plant steps each robot on its own commands as they arrive; a physics
    engine steps a trial's robots together, so it runs with the lock-step clock."""
    if clock == "realtime" and design.scenario.robot.plant == "mujoco":
        raise RuntimeFailure(f"{design.scenario.source}: robot.plant = 'mujoco' runs with "
                             "--clock lockstep (the engine steps all robots together; the "
                             "realtime plant steps each robot on its own commands)")
    if clock == "realtime" and design.scenario.fdi.test != "threshold":
        raise RuntimeFailure(f"{design.scenario.source}: fdi.test = "
                             f"'{design.scenario.fdi.test}' runs with --clock lockstep (a "
                             "realtime robot may miss a period's measurement, which the "
                             "sequential tests' exact residual model does not allow; "
                             "fdi.test = 'threshold' runs with either clock)")


def _free_ports(count: int) -> list[int]:
    socks = [socket.socket() for _ in range(count)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


TOPOLOGIES = ("mesh", "router")
ROBOT_NICE = 3   # niceness of the robot processes relative to the plant (see start_team)


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU time (s) of a running process, from /proc (None elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


class Team:
    """The running processes of a launched team (see :func:`start_team`); ``router``: the
    router process of the ``"router"`` topology, stopped by :meth:`wait`."""

    def __init__(self, design, work: Path, endpoints: list[str], procs, cmds, logs,
                 clock: str = "lockstep", router=None):
        self.design, self.work, self.endpoints, self.clock = design, work, endpoints, clock
        self.procs, self.cmds, self.logs, self.router = procs, cmds, logs, router
        self.router_cpu: float | None = None   # s, read when the router is stopped (Linux)

    def started(self, timeout: float = 120.0) -> float:
        """Wall time ``t0`` (s since the epoch) of step 0, once the plant has sent the start
        signal (it writes ``start.json``); raises ``RuntimeFailure`` after ``timeout``."""
        import json
        import time

        path = self.work / "start.json"
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if path.exists():
                try:
                    return float(json.loads(path.read_text())["t0"])
                except (ValueError, KeyError):
                    pass   # being written
            if self.procs[0].poll() is not None:
                break
            time.sleep(0.05)
        raise RuntimeFailure(f"the plant sent no start signal within {timeout} s")

    @property
    def outputs(self) -> list[str]:
        """What each process logged (plant first), from its log file."""
        return [p.read_text(errors="replace") for p in self.logs]

    def wait(self, timeout: float = 600.0, may_fail: frozenset[int] = frozenset()) -> Result:
        """Wait for every process, then assemble the result; a failure names the process.
        ``may_fail``: robot IDs whose process is expected to die (tests of crashes)."""
        names = [None, *self.design.ids]
        try:
            for p, c, log, rid in zip(self.procs, self.cmds, self.logs, names):
                p.wait(timeout=timeout)
                if p.returncode != 0 and rid not in may_fail:
                    tail = log.read_text(errors="replace")[-2000:]
                    raise RuntimeFailure(f"{c[3]} process exited with {p.returncode}: {tail}")
        finally:
            for p in self.procs:
                if p.poll() is None:
                    p.kill()
            if self.router is not None:
                self.router_cpu = _cpu_seconds(self.router.pid)
                self.router.terminate()
                try:
                    self.router.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.router.kill()
        return assemble(self.design, self.work, self.clock)


def start_team(scenario_path: str | Path, out: str | Path, secure: bool = True,
               crash: dict[int, int] | None = None, clock: str = "lockstep",
               auth: str = "hmac", topology: str = "mesh",
               robot_nice: int = ROBOT_NICE) -> Team:
    """Start the plant and one process per robot on loopback, as peers (``topology="mesh"``:
    each listens on its own port and connects to all the others) or as clients of one router
    process (``"router"``); with ``secure`` every member authenticates its messages with its
    own keys (:mod:`swarmftc.runtime.auth`, scheme ``auth``: ``"hmac"`` or ``"ed25519"``),
    generated into ``out/runtime/keys``.
    ``clock``: ``"lockstep"`` or ``"realtime"`` (:mod:`swarmftc.runtime.robot_proc`).
    ``robot_nice``: the robots run this much nicer than the plant (POSIX), since the plant
    stands for physics, which never waits for a CPU on real robots; on a loaded machine a
    late plant would otherwise hand every robot stale measurements."""
    if clock not in CLOCKS:
        raise RuntimeFailure(f"--clock {clock!r}: one of {', '.join(CLOCKS)}")
    if topology not in TOPOLOGIES:
        raise RuntimeFailure(f"--topology {topology!r}: one of {', '.join(TOPOLOGIES)}")
    scenario_path = str(Path(scenario_path).resolve())
    design = TeamDesign(load_scenario(scenario_path))
    check_plant_clock(design, clock)
    load_kernels(design, design.ids[0])   # compiled here once, if not yet: the robots load them
    work = Path(out) / "runtime"
    work.mkdir(parents=True, exist_ok=True)
    (work / "start.json").unlink(missing_ok=True)   # a previous run's
    ids = list(design.ids)
    keys = []
    if secure:
        from .auth import generate_team_keys

        keys = ["--keys", str(generate_team_keys(ids, work / "keys", auth).parent)]
    base = [sys.executable, "-m", "swarmftc.cli"]
    router = None
    if topology == "mesh":
        eps = [f"tcp/127.0.0.1:{p}" for p in _free_ports(len(ids) + 1)]
        peers = str(len(ids))

        def links(k: int) -> list[str]:
            return ["--listen", eps[k], *(arg for e in eps if e != eps[k]
                                          for arg in ("--connect", e))]
    else:
        eps = [f"tcp/127.0.0.1:{_free_ports(1)[0]}"]
        with open(work / "router.log", "wb") as fh:
            router = subprocess.Popen([*base, "router", "--listen", eps[0]], stdout=fh,
                                      stderr=subprocess.STDOUT)
        peers = "1"

        def links(k: int) -> list[str]:
            return ["--mode", "client", "--connect", eps[0]]

    cmds = [[*base, "plant", "--scenario", scenario_path, *links(0), "--out", str(work),
             "--peers", peers, "--clock", clock, *keys]]
    for k, rid in enumerate(ids, start=1):
        cmds.append([*base, "robot", "--scenario", scenario_path, "--id", str(rid),
                     *links(k), "--out", str(work), "--peers", peers, "--clock", clock, *keys,
                     *(["--crash-at", str(crash[rid])] if crash and rid in crash else [])])
    logs = [work / "plant.log", *(work / f"robot-{rid}.log" for rid in ids)]
    procs = []
    try:
        for q, (c, log) in enumerate(zip(cmds, logs)):
            lower = (lambda: os.nice(robot_nice)) if q and robot_nice and os.name == "posix" \
                else None
            with open(log, "wb") as fh:  # a file, never a pipe: a full pipe would stall a robot
                procs.append(subprocess.Popen(c, stdout=fh, stderr=subprocess.STDOUT,
                                              preexec_fn=lower))
    except BaseException:   # Ctrl-C or a failed start: no process of a half team left
        for p in [*procs, *([router] if router is not None else [])]:
            p.kill()
        raise
    return Team(design, work, eps, procs, cmds, logs, clock, router)


def launch(scenario_path: str | Path, out: str | Path, clock: str = "lockstep",
           timeout: float = 600.0, secure: bool = True, auth: str = "hmac",
           topology: str = "mesh", foxglove: int | None = None) -> Result:
    """Run a scenario as processes (see module docstring) and return its Result;
    ``foxglove``: a port on which to serve the live run to Foxglove while it runs
    (:class:`~swarmftc.mcaplog.live.LiveView`, loopback)."""
    if auth not in SCHEMES:
        raise RuntimeFailure(f"--auth {auth!r}: one of {', '.join(SCHEMES)}")
    view = None
    if foxglove is not None:
        from ..mcaplog.live import LiveView

        view = LiveView(TeamDesign(load_scenario(scenario_path)), Path(out) / "runtime",
                        foxglove)
        view.start()   # before the team: a viewer can connect while it starts
    try:
        return start_team(scenario_path, out, secure, clock=clock, auth=auth,
                          topology=topology).wait(timeout)
    finally:
        if view is not None:
            view.stop()


def assemble(design: TeamDesign, work: Path, clock: str = "lockstep") -> Result:
    """A Result from the plant's and every robot's logs in ``work``
    (:func:`~swarmftc.runtime.collect.assemble_logs`)."""
    from .collect import assemble_logs
    from .robot_record import recover_logs

    recover_logs(work)   # what a killed robot process left
    robots = {rid: work / f"robot-{rid}.npz" for rid in design.ids
              if (work / f"robot-{rid}.npz").exists()}
    return assemble_logs(design, work / "plant.npz", robots, clock)
