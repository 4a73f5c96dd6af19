"""Separate hosts on one Linux machine, for rehearsing a team across machines: each host a
network namespace with one interface (``eth0``, its own address on a private subnet), all
joined by a bridge in a switch namespace of their own, the way a team's computers sit on
one switch. Needs root and iproute2; packet loss needs iptables. Nothing of the machine's
own network is touched, and :meth:`Testbed.close` removes every namespace (and with them
their interfaces and rules).

Faults between hosts, each bounded in time:

- :meth:`Testbed.cut`: a host's interface down for a while (a cable pulled, a radio out
  of range), then up again;
- :meth:`Testbed.split`: two groups of hosts that cannot reach each other for a while
  (each keeps its own links, and both the hosts in neither group), with iptables;
- :meth:`Testbed.loss`: a share of the packets a host receives dropped (iptables'
  ``statistic`` match: ``random`` draws from the kernel, not seedable; ``nth`` drops every
  ``1/p``-th packet, the same in every run).

- :meth:`Testbed.delay`: latency added between hosts. This kernel has no ``netem`` (``tc
  qdisc ... netem`` is refused), so the delay is added above the packets: a forwarding proxy
  (:mod:`~swarmftc.runtime.delay_proxy`) in the switch namespace holds every byte of every
  TCP connection between the chosen hosts for the delay, and ``iptables`` DNAT rules on each
  host send its connections to the others through it (the command lines keep the hosts' real
  addresses). Loss then still acts on the packets (each host's input), and TCP repairs it
  as it would on a real link. Where the kernel has netem, ``ip netns exec <host> tc qdisc
  add dev eth0 root netem delay 20ms`` does it at the packet level.

:func:`start_hosted_team` starts a plant and one robot per host with the command lines the
README gives for separate machines (``swarmftc plant`` / ``swarmftc robot``, explicit
endpoints, each host with only its own key file), and
:func:`~swarmftc.runtime.collect.collect` (``swarmftc collect``) assembles the outputs from
their logs.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

from ..errors import SwarmFTCError
from .auth import generate_team_keys, member

PORT = 7447   # every host listens on the same port: each has an address of its own
PROXY_PORT = 9000   # the delay proxy forwards port PROXY_PORT + k to host k's PORT


class TestbedError(SwarmFTCError):
    """A namespace, interface or rule could not be made (the command and its output)."""


def _ip(*args: str) -> None:
    res = subprocess.run(["ip", *args], capture_output=True, text=True)
    if res.returncode != 0:
        raise TestbedError(f"ip {' '.join(args)}: {res.stderr.strip()}")


def available() -> str | None:
    """None if namespaces can be made here, else why not (for tests to skip on)."""
    if os.name != "posix" or os.geteuid() != 0:
        return "needs root"
    if shutil.which("ip") is None:
        return "needs iproute2 (ip)"
    probe = f"swprobe{os.getpid()}"
    res = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if res.returncode != 0:
        return f"ip netns add: {res.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


class Testbed:
    """``hosts`` namespaces on one bridge (module docstring). Host ``k`` (0-based) is named
    :meth:`host` and has address :meth:`address`; use as a context manager."""

    __test__ = False   # not a pytest class

    def __init__(self, hosts: int, tag: str | None = None, rto_min: float | None = None):
        tag = tag or f"{os.getpid() % 100000}"
        self.count, self.tag = hosts, tag
        self.rto_min = rto_min   # s, TCP's least retransmission timeout on the subnet
        self.net = 40 + os.getpid() % 200   # 10.<net>.0.0/24, private
        self.switch = f"sw{tag}s"
        self.events: list[tuple[float, str]] = []   # (wall time, what happened)
        self._timers: list[threading.Timer] = []
        self._made: list[str] = []
        self._proxy: subprocess.Popen | None = None
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    def host(self, k: int) -> str:
        return f"sw{self.tag}h{k}"

    def address(self, k: int) -> str:
        return f"10.{self.net}.0.{k + 1}"

    @property
    def switch_address(self) -> str:
        """The switch namespace's own address on the bridge (where the delay proxy listens)."""
        return f"10.{self.net}.0.254"

    def _build(self) -> None:
        _ip("netns", "add", self.switch)
        self._made.append(self.switch)
        self._exec(self.switch, "ip", "link", "add", "br0", "type", "bridge")
        self._exec(self.switch, "ip", "link", "set", "br0", "up")
        self._exec(self.switch, "ip", "addr", "add", f"{self.switch_address}/24", "dev", "br0")
        for k in range(self.count):
            ns = self.host(k)
            _ip("netns", "add", ns)
            self._made.append(ns)
            port = f"p{k}"
            _ip("link", "add", "eth0", "netns", ns, "type", "veth", "peer", "name", port,
                "netns", self.switch)
            self._exec(self.switch, "ip", "link", "set", port, "master", "br0")
            self._exec(self.switch, "ip", "link", "set", port, "up")
            self._exec(ns, "ip", "addr", "add", f"{self.address(k)}/24", "dev", "eth0")
            self._exec(ns, "ip", "link", "set", "eth0", "up")
            self._exec(ns, "ip", "link", "set", "lo", "up")
            if self.rto_min is not None:
                self._rto_min(ns, "eth0", self.address(k))
        if self.rto_min is not None:
            self._rto_min(self.switch, "br0", self.switch_address)

    def _rto_min(self, ns: str, dev: str, src: str) -> None:
        """The subnet's route in ``ns`` with TCP's least retransmission timeout set to
        :attr:`rto_min` (Linux's default is 200 ms)."""
        self._exec(ns, "ip", "route", "change", f"10.{self.net}.0.0/24", "dev", dev, "proto",
                   "kernel", "scope", "link", "src", src, "rto_min",
                   f"{max(1, round(self.rto_min * 1000))}ms")

    def _exec(self, ns: str, *cmd: str) -> None:
        res = subprocess.run(["ip", "netns", "exec", ns, *cmd], capture_output=True, text=True)
        if res.returncode != 0:
            raise TestbedError(f"{ns}: {' '.join(cmd)}: {res.stderr.strip()}")

    def popen(self, k: int, args: list[str], log: Path) -> subprocess.Popen:
        """Start ``args`` on host k, its output into the file ``log``."""
        with open(log, "wb") as fh:
            return subprocess.Popen(["ip", "netns", "exec", self.host(k), *args], stdout=fh,
                                    stderr=subprocess.STDOUT)

    def _later(self, delay: float, fn, *args) -> None:
        timer = threading.Timer(max(0.0, delay), fn, args)
        timer.daemon = True
        timer.start()
        self._timers.append(timer)

    def _link(self, k: int, state: str) -> None:
        self._exec(self.host(k), "ip", "link", "set", "eth0", state)
        self.events.append((time.time(), f"host {k} eth0 {state}"))

    def cut(self, k: int, at: float, duration: float) -> None:
        """Host k's interface down from wall time ``at`` for ``duration`` s."""
        self._later(at - time.time(), self._link, k, "down")
        self._later(at + duration - time.time(), self._link, k, "up")

    def split(self, one: list[int], other: list[int], at: float, duration: float) -> None:
        """Hosts ``one`` and hosts ``other`` cannot reach each other from wall time ``at``
        for ``duration`` s (each drops what it receives from across the split); within a
        side, and to any host in neither (the plant: each robot's own sensors), every
        link stays. Needs iptables."""
        if shutil.which("iptables") is None:
            raise TestbedError("a split needs iptables (Debian package iptables)")
        one, other = sorted(set(one)), sorted(set(other))
        if set(one) & set(other):
            raise TestbedError(f"split {one} | {other}: a host on both sides")
        rules = [(k, ["INPUT", "-i", "eth0", "-s", self.address(q), "-j", "DROP"])
                 for a, b in ((one, other), (other, one)) for k in a for q in b]

        def apply(flag: str, what: str) -> None:
            for k, rule in rules:
                self._exec(self.host(k), "iptables", flag, *rule)
            self.events.append((time.time(), f"split {one} | {other} {what}"))

        self._later(at - time.time(), apply, "-A", "on")
        self._later(at + duration - time.time(), apply, "-D", "off")

    def loss(self, k: int, probability: float, at: float | None = None,
             duration: float | None = None, mode: str = "random") -> None:
        """Drop ``probability`` of the packets host k receives (``mode`` ``"random"`` or
        ``"nth"``, module docstring), from wall time ``at`` (now) for ``duration`` s (to
        the end)."""
        if not 0.0 < probability < 1.0:
            raise TestbedError(f"loss probability {probability}: in (0, 1)")
        if shutil.which("iptables") is None:
            raise TestbedError("packet loss needs iptables (Debian package iptables)")
        match = (["--mode", "random", "--probability", f"{probability:.6f}"] if mode == "random"
                 else ["--mode", "nth", "--every", str(round(1 / probability)), "--packet", "0"])
        rule = ["INPUT", "-i", "eth0", "-m", "statistic", *match, "-j", "DROP"]

        def add() -> None:
            self._exec(self.host(k), "iptables", "-A", *rule)
            self.events.append((time.time(), f"host {k} loss {probability:g} on"))

        def remove() -> None:
            self._exec(self.host(k), "iptables", "-D", *rule)
            self.events.append((time.time(), f"host {k} loss off"))

        self._later(0.0 if at is None else at - time.time(), add)
        if duration is not None:
            self._later((time.time() if at is None else at) + duration - time.time(), remove)

    def delay(self, hosts: list[int], seconds: float, jitter: float = 0.0, seed: int = 0,
              at: float | None = None, duration: float | None = None) -> None:
        """Every TCP connection between two of ``hosts`` (each way) delayed by ``seconds``
        plus a uniform jitter in ``[0, jitter]`` s drawn from ``seed``, from wall time ``at``
        (now) for ``duration`` s (to the end); outside that, bytes pass without added delay
        but still through the proxy. Call before the processes start: connections made
        earlier bypass it. Needs iptables (module docstring). A :meth:`split` judges
        packets by their source address, which the proxy replaces with its own: do not
        combine the two."""
        if shutil.which("iptables") is None:
            raise TestbedError("a delay needs iptables (Debian package iptables)")
        if self._proxy is not None:
            raise TestbedError("delay: this testbed already has one")
        hosts = sorted(set(hosts))
        if len(hosts) < 2 or not all(0 <= k < self.count for k in hosts):
            raise TestbedError(f"delay between hosts {hosts}: at least two of 0..{self.count - 1}")
        routes = [f"{self.switch_address}:{PROXY_PORT + q}={self.address(q)}:{PORT}"
                  for q in hosts]
        start = time.time() if at is None else at
        cmd = [sys.executable, "-m", "swarmftc.runtime.delay_proxy", "--delay", str(seconds),
               "--jitter", str(jitter), "--seed", str(seed), "--from", repr(start),
               *(["--until", repr(start + duration)] if duration is not None else []),
               *(arg for r in routes for arg in ("--route", r))]
        try:
            self._proxy = subprocess.Popen(["ip", "netns", "exec", self.switch, *cmd],
                                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                           text=True)
        except OSError as exc:
            raise TestbedError(f"delay proxy: {exc}") from None
        line = self._proxy.stdout.readline().strip()
        if line != "ready":
            self._proxy.kill()
            rest = self._proxy.communicate()[0].strip()
            self._proxy = None
            raise TestbedError(f"delay proxy did not start: {line} {rest}".strip())
        threading.Thread(target=self._proxy.stdout.read, daemon=True).start()   # drain
        for k in hosts:
            for q in hosts:
                if q != k:
                    self._exec(self.host(k), "iptables", "-t", "nat", "-A", "OUTPUT", "-p",
                               "tcp", "-d", self.address(q), "--dport", str(PORT), "-j",
                               "DNAT", "--to-destination",
                               f"{self.switch_address}:{PROXY_PORT + q}")
        self.events.append((time.time(), f"hosts {hosts} delay {seconds:g} s "
                                         f"jitter {jitter:g} s on"))

    def close(self) -> None:
        for timer in self._timers:
            timer.cancel()
        if self._proxy is not None:
            self._proxy.kill()
            self._proxy.wait()
            self._proxy = None
        for ns in reversed(self._made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self._made.clear()

    def __enter__(self) -> Testbed:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class HostedTeam:
    """The plant (host 0) and the robots (hosts 1..m) of :func:`start_hosted_team`."""

    def __init__(self, testbed: Testbed, procs, logs, dirs, cmds):
        self.testbed, self.procs, self.logs, self.dirs = testbed, procs, logs, dirs
        self.cmds = cmds   # each process's command line
        self.events: list[tuple[float, str]] = []   # (wall time, what happened)

    def kill_one(self, k: int) -> None:
        """Kill host k's process (SIGKILL: no goodbye, no log of its own)."""
        self.procs[k].kill()
        self.procs[k].wait()
        self.events.append((time.time(), f"host {k} process killed"))

    def start_again(self, k: int) -> None:
        """Start host k's process again with the same command line (its output appended
        to the same log file)."""
        with open(self.logs[k], "ab") as fh:
            self.procs[k] = subprocess.Popen(["ip", "netns", "exec", self.testbed.host(k),
                                              *self.cmds[k]], stdout=fh,
                                             stderr=subprocess.STDOUT)
        self.events.append((time.time(), f"host {k} process started again"))

    def wait(self, timeout: float = 600.0) -> list[int]:
        """Every process's exit status (plant first), killing what outlives ``timeout``."""
        end = time.monotonic() + timeout
        codes = []
        for p in self.procs:
            try:
                codes.append(p.wait(timeout=max(0.1, end - time.monotonic())))
            except subprocess.TimeoutExpired:
                p.kill()
                codes.append(p.wait())
        return codes

    def kill(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def start_hosted_team(testbed: Testbed, scenario: str | Path, ids: list[int], out: Path,
                      clock: str = "realtime", protocol: str = "tcp") -> HostedTeam:
    """The plant on host 0 and robot ``ids[k-1]`` on host k, each with the README's
    command line for separate machines, its own directory ``out/<member>`` for its log and
    only its own key file (with ``team.json``); ``protocol``: Zenoh's link, ``"tcp"`` (what
    the runtime is tested with) or ``"udp"``."""
    out = Path(out)
    keys = out / "keys"
    generate_team_keys(ids, keys)
    base = [sys.executable, "-m", "swarmftc.cli"]
    members = [None, *ids]
    procs, logs, dirs, cmds = [], [], [], []
    for k, rid in enumerate(members):
        name = member(rid)
        home = out / name
        (home / "keys").mkdir(parents=True, exist_ok=True)
        shutil.copy(keys / "team.json", home / "keys")
        shutil.copy(keys / f"{name}.links.json", home / "keys")
        links = ["--listen", f"{protocol}/{testbed.address(k)}:{PORT}",
                 *(arg for q in range(len(members)) if q != k
                   for arg in ("--connect", f"{protocol}/{testbed.address(q)}:{PORT}"))]
        role = ["plant"] if rid is None else ["robot", "--id", str(rid)]
        cmd = [*base, *role, "--scenario", str(scenario), *links, "--peers",
               str(len(members) - 1), "--keys", str(home / "keys"), "--out", str(home),
               "--clock", clock]
        log = home / f"{name}.log"
        procs.append(testbed.popen(k, cmd, log))
        logs.append(log)
        dirs.append(home)
        cmds.append(cmd)
    return HostedTeam(testbed, procs, logs, dirs, cmds)


def _started(path: Path, plant: subprocess.Popen, timeout: float = 120.0) -> float:
    """The run's ``t0`` from the plant's ``start.json`` once it is there (whole)."""
    import json

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            return float(json.loads(path.read_text())["t0"])
        except (OSError, ValueError, KeyError):
            if plant.poll() is not None:
                break
            time.sleep(0.02)
    raise TestbedError(f"{path}: the plant sent no start signal within {timeout:g} s")


def hosted_run(scenario: str | Path, ids: list[int], out: Path, *, cut=None,
               split=None, loss: float | None = None, restart=None,
               delay: float | None = None, delay_plant: bool = False,
               rto_min: float | None = None, timeout: float = 180.0,
               clock: str = "realtime"):
    """One run of :func:`start_hosted_team` on a fresh :class:`Testbed`: ``cut`` (host,
    start s after ``t0``, duration s) takes a host's interface down, ``split`` (hosts,
    other hosts, start, duration) parts two groups of hosts, ``loss`` drops that share of the
    packets every host receives, ``restart`` (host, start, seconds down) kills the
    process on that host and starts it again with the same command line, ``delay`` (s)
    adds that latency each way between the robots' hosts (and the plant's too if
    ``delay_plant``: the plant stands for the physics and each robot's own sensors, which
    no network delays on a real team), ``rto_min`` (s) sets TCP's least retransmission
    timeout on every host (:class:`Testbed`). Returns the collected
    :class:`~swarmftc.sim.result.Result`, every process's exit status (plant first), the
    testbed's events and each process's log text by file name."""

    from .collect import collect

    with Testbed(len(ids) + 1, rto_min=rto_min) as bed:
        if loss:
            for k in range(len(ids) + 1):
                bed.loss(k, loss)
        if delay:
            bed.delay(list(range(0 if delay_plant else 1, len(ids) + 1)), delay)
        team = start_hosted_team(bed, scenario, ids, out, clock=clock)
        try:
            if cut or split or restart:
                t0 = _started(team.dirs[0] / "start.json", team.procs[0])
                if cut:
                    bed.cut(cut[0], t0 + cut[1], cut[2])
                if split:
                    bed.split(list(split[0]), list(split[1]), t0 + split[2], split[3])
                if restart:
                    bed._later(t0 + restart[1] - time.time(), team.kill_one, restart[0])
                    bed._later(t0 + restart[1] + restart[2] - time.time(), team.start_again,
                               restart[0])
                    while len(team.events) < 2 and time.time() < t0 + timeout:
                        time.sleep(0.05)   # the process is started again before the wait
            codes = team.wait(timeout=timeout)
        finally:
            team.kill()
        events = sorted(bed.events + team.events)
    logs = {log.name: log.read_text(errors="replace") for log in team.logs}
    return collect(team.dirs), codes, events, logs
