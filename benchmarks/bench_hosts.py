"""Reliability across separate hosts: each behaviour of ``tests/test_hosts.py`` run N times
in a row (root only: network namespaces), one line per run with what decides it: false
alarms, healthy robots excluded, who isolated the faulty robot and when, the undecided
periods per robot and the final formation error.

    python benchmarks/bench_hosts.py [--runs 10] [--only cut,long,...,lossy_delay] [--paper]
                                     [--load K]

Behaviours: ``cut`` (robot 3's interface down 0.5 s at 6 s, silence_timeout 1.5 s:
nobody excluded; the line says how long robot 4 did not hear robot 3: back from the cut,
robot 3's periods wait for its in-neighbours' messages, which TCP's backed-off resends
still hold, and a waiting period sends nothing), ``long`` (robot 4
down 3 s, silence_timeout 1 s, no fault: it alone excluded, as silent), ``split``
(robots 1, 2 and robots 3, 4, 5 apart for 3 s, no fault: each side excludes the other's
robots it hears, and agrees on its roster), ``restart`` (the plant's process killed at 6 s
and started again 1 s later: it resumes, and the run goes on as ``cut``'s),
``robot_restart`` (robot 3's process killed at 6 s and started again 1 s later: the new
process stays out and exits 4, its teammates exclude robot 3 as silent), ``loss`` (5 %
packet loss at every host: no false alarm, no healthy robot excluded), ``lossy_delay``
(5 % loss at every host and 20 ms added each way between the robots' hosts, TCP's
``rto_min`` 10 ms: no false alarm, robot 2 isolated by every teammate).

The runs use ``tests/test_hosts.py``'s 20 s scenario (robot 2 faulty from 12 s); ``--paper``
runs ``scenarios/paper.toml`` itself (120 s, robot 2 faulty from 60 s) for the behaviours
whose faults between hosts do not depend on the run's times (``loss``, ``lossy_delay``).
Each line also gives how long the run took on the wall clock (start-up included): a team
whose periods wait for inputs runs behind its clock when the network is slow.

``--load K`` runs K busy processes (a Python loop each) for the whole benchmark: the team
then shares the 2 cores with them, as with other work on a robot's computer. ``restart``'s
lines also say when the restarted plant's measurements came back (s after ``t0``, robot
1's view): its process must import, design and connect on what CPU is left.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

SPLIT_EXCLUSIONS = {1: {4, 5}, 2: {4, 5}, 3: {1, 2}, 4: {1, 2}, 5: {1, 2}}
BEHAVIOURS = {   # name: (faults, faults between hosts, robots the team must exclude)
    "cut": (True, {"cut": (3, 6.0, 0.5)}, {2}),
    "long": (False, {"cut": (4, 6.0, 3.0)}, {4}),
    "split": (False, {"split": ([1, 2], [3, 4, 5], 6.0, 3.0)}, None),
    "restart": (True, {"restart": (0, 6.0, 1.0)}, {2}),
    "robot_restart": (True, {"restart": (3, 6.0, 1.0)}, {2, 3}),
    "loss": (True, {"loss": 0.05}, {2}),
    "lossy_delay": (True, {"loss": 0.05, "delay": 0.02, "rto_min": 0.01}, {2}),
}
PAPER = HERE.parent / "scenarios" / "paper.toml"


def one(name: str, work: Path, paper: bool = False) -> tuple[bool, str]:
    from swarmftc.runtime import testbed
    from swarmftc.sim.result import excluded_by_team
    from test_hosts import CUT_SILENCE, SILENCE, scenario

    faults, between, expected = BEHAVIOURS[name]
    if paper and name not in ("loss", "lossy_delay"):
        raise SystemExit(f"bench_hosts: --paper runs loss and lossy_delay only, not {name}")
    path = PAPER if paper else scenario(work, faults=faults,
                                        silence=CUT_SILENCE if name == "cut" else SILENCE)
    res, codes, _, _ = testbed.hosted_run(path, [1, 2, 3, 4, 5], work / "hosts",
                                          timeout=1800.0 if paper else 180.0, **between)
    s = res.summary()
    gone = {res.ids[p] for p in excluded_by_team(res.resizes)}
    isolators = sorted({d["observer"] for d in s["detections"] if d["robot"] == 2})
    undecided = [int(np.load(work / "hosts" / f"robot-{r}" / f"robot-{r}.npz")["undecided"])
                 for r in [1, 2, 3, 4, 5]]
    # a robot process started again during a run stays out and exits 4 (runtime.control)
    want = [0, 0, 0, 4, 0, 0] if name == "robot_restart" else [0] * 6
    ok = codes == want and not s["false_alarms"]
    if expected is not None:
        ok = ok and gone == expected
    else:   # the split: each observer's own exclusions
        each: dict[int, set[int]] = {}
        for r in s["resizes"]:
            each.setdefault(r["observer"], set()).add(r["robot"])
        ok = ok and each == SPLIT_EXCLUSIONS and not s["detections"]
        gone = each
    if faults:
        ok = ok and set(isolators) >= ({1, 4, 5} if name == "robot_restart" else {1, 3, 4, 5})
    back, logs = "", work / "hosts"
    if name == "restart":
        back = f"plant back at {plant_back(logs / 'robot-1' / 'robot-1.npz'):.2f} s "
    elif name == "cut":   # robot 4 hears robot 3 (roster position 2) directly
        back = f"robot 3 unheard at 4 for {longest_gap(logs / 'robot-4' / 'robot-4.npz', 2):.2f} s "
    line = (f"{back}exit {codes} false alarms {len(s['false_alarms'])} excluded "
            f"{gone if isinstance(gone, dict) else sorted(gone)} "
            f"robot 2 isolated by {isolators} "
            f"at {[round(d['time'], 2) for d in s['detections'] if d['robot'] == 2]} "
            f"undecided {undecided} formation error {s['final']['formation_error']:.4f} m")
    return ok, line


def plant_back(log: Path, dt: float = 0.01, killed: float = 6.0) -> float:
    """When (s after ``t0``, on the wall clock) the robot whose log is ``log`` first used a
    measurement newer than the one it had when the plant was killed at ``killed`` s (its
    period's slot plus its lag); NaN if none came."""
    from test_hosts import period_walls

    d = np.load(log)
    steps = d["meas_step"]
    s = round(killed / dt)
    newer = np.flatnonzero(steps[s:] > steps[s] + 1)
    return float(period_walls(d["lag"], s + newer[0], dt)) if len(newer) else float("nan")


def longest_gap(log: Path, sender: int, dt: float = 0.01) -> float:
    """The longest wall time (s) between two periods of the robot whose log is ``log``
    that used a message of roster position ``sender``: how long a cut kept it unheard."""
    from test_hosts import period_walls

    d = np.load(log)
    walls = period_walls(d["lag"], np.flatnonzero(np.isfinite(d["age"][:, sender])), dt)
    return float(np.diff(walls).max()) if len(walls) > 1 else float("nan")


def main() -> None:
    from swarmftc.runtime import testbed

    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--only", default="cut,long,split,restart,robot_restart")
    ap.add_argument("--paper", action="store_true", help="scenarios/paper.toml (module doc)")
    ap.add_argument("--load", type=int, default=0, metavar="K",
                    help="K busy processes alongside (module doc)")
    args = ap.parse_args()
    why = testbed.available()
    if why is not None:
        sys.exit(f"bench_hosts: network namespaces unavailable here ({why})")
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(args.load)]
    try:
        run_all(args)
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()


def run_all(args) -> None:
    if args.load:
        print(f"{args.load} busy processes alongside", flush=True)
    for name in args.only.split(","):
        passed = 0
        for run in range(args.runs):
            with tempfile.TemporaryDirectory() as tmp:
                t = time.monotonic()
                ok, line = one(name, Path(tmp), args.paper)
                passed += ok
                print(f"{name} run {run + 1}: {'PASS' if ok else 'FAIL'} "
                      f"({time.monotonic() - t:.0f} s) {line}", flush=True)
        print(f"{name}: {passed} of {args.runs} passed\n", flush=True)


if __name__ == "__main__":
    main()
