"""The distributed runtime under load: N robot processes and a plant at 1/dt, realtime clock.

Prints, for a team of N robots (default 20) at 100 Hz for 30 s on this machine, one process
per robot plus the plant, peers over Zenoh on loopback, every message authenticated:

- control periods missed per robot (a period that ended after its deadline),
- message latency, from the sender's clock when it sends to Zenoh's receive stamp in the
  receiving session (so not the time a sample then waits for the robot's loop), and
  message age at use (send to the period that uses it, from period 1 on: just under one
  period by design, since a message is used in the period after it is sent, and over it
  whenever the receiving period starts late), p50 and p99 over all robots (target: p99
  latency under one period, 10 ms),
- how late the robots' periods started (p50 / p99),
- CPU per robot process (s and % of one core) and peak memory (RSS) per process,
- and what the team did (detections, false alarms, final team).

    python benchmarks/bench_runtime.py [--robots 20] [--duration 30] [--rate 100]
                                       [--topology mesh|router] [--runs 1] [--load 0]

``--load K`` starts K competing processes beside the team, each a plain Python loop that
keeps one core busy from before the team starts until it ends (as root at nice -15, so
that it holds its core whatever the team does; the line it prints says how many cores it
used); ``--runs R`` repeats the run R times
and ends with one line per run: missed and undecided periods, the isolation delay of robot
2's fault (first and last teammate), false alarms, healthy robots excluded (as silent or
otherwise) and the final formation error.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from swarmftc.runtime.launch import ROBOT_NICE, start_team


def scenario_text(robots: int, duration: float, rate: float, fault_at: float) -> str:
    ids = list(range(1, robots + 1))
    return f"""
name = "bench-runtime"
[team]
ids = {ids}
dim = 2
[graph]
kind = "ring_chords"
[gains]
observer = 5.0
control = 3.0
[noise]
std = 0.03
[mission]
centroid = {{ kind = "line", start = [0.0, 0.0], velocity = [0.02, 0.0] }}
formation = {{ kind = "polygon", radius = {0.06 * robots:.2f} }}
[initial]
spread = 0.5
[[faults]]
robot = 2
start = {fault_at}
kind = "constant"
value = [0.5, 0.5]
[fdi]
thresholds = "statistical"
max_detection_delay = 6.0
[sim]
duration = {duration}
dt = {1.0 / rate}
seed = 1
"""


def pct(values, q) -> str:
    return f"{np.percentile(values, q) * 1e3:6.2f}" if len(values) else "   n/a"


BUSY = "while True:\n    pass\n"   # one core kept busy
LOAD_NICE = -15   # the load's nice level (root only): above the team's, so it takes its core


def start_load(count: int) -> list[subprocess.Popen]:
    """``count`` processes that each keep one core busy until killed. As root they run
    at nice :data:`LOAD_NICE`, so that the team's processes cannot take the core back
    (at the normal level 21 team processes leave one busy loop a quarter of a core)."""
    def raise_priority() -> None:
        if os.geteuid() == 0:
            os.nice(LOAD_NICE)

    return [subprocess.Popen([sys.executable, "-c", BUSY], preexec_fn=raise_priority)
            for _ in range(count)]


def stop_load(procs: list[subprocess.Popen]) -> float:
    """Kill the load; returns the CPU seconds it used (all its processes)."""
    used = 0.0
    for p in procs:
        try:
            with open(f"/proc/{p.pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            used += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except OSError:
            pass
        p.kill()
        p.wait()
    return used


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", type=int, default=20)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--topology", choices=["mesh", "router"], default="mesh",
                    help="Zenoh peers in a full mesh, or clients of one router process")
    ap.add_argument("--out", type=Path, default=None, help="keep the run's files here")
    ap.add_argument("--runs", type=int, default=1, help="repeat the run this many times")
    ap.add_argument("--load", type=int, default=0,
                    help="competing processes, each keeping one core busy during the run")
    args = ap.parse_args()
    lines = []
    for run in range(args.runs):
        if args.runs > 1:
            print(f"=== run {run + 1} of {args.runs} ===")
        lines.append(one_run(args))
        print(flush=True)
    if args.runs > 1:
        print(f"{args.runs} runs, {args.robots} robots, {args.rate:g} Hz, {args.duration:g} s, "
              f"competing load: {args.load} busy core(s)")
        for run, line in enumerate(lines):
            print(f"run {run + 1}: {line}")


def one_run(args) -> str:
    fault_at = round(args.duration / 2, 2)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = args.out or Path(tmp)
        tmp.mkdir(parents=True, exist_ok=True)
        path = Path(tmp) / "team.toml"
        path.write_text(scenario_text(args.robots, args.duration, args.rate, fault_at))
        load = start_load(args.load)
        try:
            t0 = time.perf_counter()
            team = start_team(path, Path(tmp) / "out", clock="realtime",
                              topology=args.topology)
            result = team.wait(timeout=args.duration * 4 + 120)
            wall = time.perf_counter() - t0
        finally:
            load_cpu = stop_load(load)
        work = team.work
        logs = [np.load(work / f"robot-{rid}.npz") for rid in team.design.ids]
        plant = np.load(work / "plant.npz")
        rss = [int(z["max_rss"]) for z in logs]
        plant_rss = int(plant["max_rss"])
    periods = round(args.duration * args.rate) + 1
    cores = os.cpu_count()
    where = ("peers in a full mesh" if args.topology == "mesh"
             else "clients of one router process")
    print(f"swarmftc runtime benchmark: {args.robots} robot processes + plant, "
          f"{args.rate:g} Hz for {args.duration:g} s (realtime clock, HMAC-authenticated messages, "
          f"Zenoh on loopback, {where}, robots {ROBOT_NICE} nice levels below the plant), "
          f"{cores} cores; {wall:.1f} s wall in all")
    if args.load:
        print(f"competing load: {args.load} busy process(es), {load_cpu:.1f} CPU s used "
              f"({load_cpu / wall:.2f} cores over the run)")
    print()
    missed = np.array([int(z["missed"]) for z in logs])
    print(f"missed periods per robot (of {periods}): median {np.median(missed):.0f}, "
          f"max {missed.max()}, total {missed.sum()} ({missed.sum() / missed.size / periods:.2%})"
          f"; plant ticks missed {int(plant['missed'])}")
    undecided = np.array([int(z["undecided"]) for z in logs])
    share = undecided.sum() / undecided.size / periods
    print(f"periods without FDI decisions (late or stale inputs) per robot: median "
          f"{np.median(undecided):.0f}, max {undecided.max()} ({share:.2%})")
    lat = np.concatenate([z["latency"] for z in logs])
    age = np.concatenate([z["age"][1:].ravel() for z in logs])   # period 0 uses the
    age = age[np.isfinite(age)]                                     # start-up message
    mage = np.concatenate([z["meas_age"] for z in logs])
    mage = mage[np.isfinite(mage)]
    period_ms = 1e3 / args.rate
    print(f"estimate latency, send -> arrival (ms): p50 {pct(lat, 50)}  p99 {pct(lat, 99)}"
          f"   (target p99 < {period_ms:g} ms; {len(lat)} messages)")
    print(f"estimate age at use (ms):               p50 {pct(age, 50)}  p99 {pct(age, 99)}"
          f"   (one period = {period_ms:g} ms by design)")
    print(f"measurement age at use (ms):            p50 {pct(mage, 50)}  p99 {pct(mage, 99)}"
          f"   (half a period = {period_ms / 2:g} ms by design)")
    lag = np.concatenate([z["lag"] for z in logs])
    print(f"period start after its slot (ms):       p50 {pct(lag, 50)}  p99 {pct(lag, 99)}"
          f"   (later than {period_ms / 2:g} ms: {np.mean(lag > 0.5 / args.rate):.2%} of periods)")
    cpu = np.array([float(z["cpu"]) for z in logs])
    busy = np.array([float(z["wall"]) for z in logs])
    print(f"CPU per robot process: median {np.median(cpu):.2f} s "
          f"({np.median(cpu / busy):.1%} of one core), max {cpu.max():.2f} s; "
          f"all robots {cpu.sum() / busy.mean():.2f} cores")
    parts = np.concatenate([z["cpu_period"] for z in logs]) * 1e6
    print("robot loop CPU per period (us, median / p90): "
          + ", ".join(f"{name} {np.median(parts[:, q]):.0f} / {np.percentile(parts[:, q], 90):.0f}"
                      for q, name in enumerate(("read and check messages", "RobotNode.step",
                                                "encode, sign and publish"))))
    print(f"memory per process (peak RSS): robots median {np.median(rss) / 2**20:.0f} MiB, "
          f"max {max(rss) / 2**20:.0f} MiB; plant {plant_rss / 2**20:.0f} MiB "
          f"(plant CPU {float(plant['cpu']):.2f} s)")
    if team.router is not None:
        print(f"router process CPU: {team.router_cpu:.2f} s over the whole run "
              f"({team.router_cpu / busy.mean():.1%} of one core)")
    s = result.summary()
    dropped = {}
    for z in logs:
        for k, v in json.loads(str(z["dropped"])).items():
            dropped[k] = dropped.get(k, 0) + v
    lost = sum(sum(json.loads(str(z["gaps"])).values()) for z in logs if "gaps" in z)
    det = [d for d in s["detections"] if d["robot"] == 2 and d["observer"] != 2]
    print(f"\nteam: robot 2 faulty at {fault_at:g} s isolated by {len(det)} of "
          f"{args.robots - 1} teammates (first {min((d['time'] for d in det), default=None)} s,"
          f" last {max((d['time'] for d in det), default=None)} s); false alarms "
          f"{len(s['false_alarms'])}; final team of {len(s['final']['team'])}, formation "
          f"error {s['final']['formation_error']:.4f} m; dropped messages {dropped or 0}; "
          f"estimates lost in transit {lost}")
    healthy_out = sorted({r["robot"] for r in s["resizes"]} - {2})
    behind = float(np.median([z["lag"][-1] for z in logs]))
    times = sorted(d["time"] - fault_at for d in det)
    delay = (f"isolation delay {times[0]:.2f} to {times[-1]:.2f} s by {len(det)} of "
             f"{args.robots - 1}" if times else "robot 2 NOT isolated")
    print(f"the team's last period started {behind:.2f} s after its slot (median over robots)")
    return (f"missed {missed.sum() / missed.size / periods:.2%}, undecided {share:.2%}, "
            f"last period {behind:.1f} s behind, "
            f"{delay}, false alarms {len(s['false_alarms'])}, healthy robots excluded "
            f"{healthy_out or 'none'}, final formation error "
            f"{s['final']['formation_error']:.4f} m")


if __name__ == "__main__":
    main()
