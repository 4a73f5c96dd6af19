"""Monte Carlo throughput, measured in one run on this machine.

Prints: 1,000 trials of the paper scenario batched (one process: blocks of trials as SIMD
lanes, blocks over the cores; target: under 20 s on 2 cores) and the speed-up over running
the same trials one by one (target: at least 10x); the same 1,000 trials as a sweep on
the local process pool and on a local Dask cluster of 2 worker processes; then the tests
on the residuals side by side on the same trials (``--test-trials``, the paper scenario with
a 0.01 m/s fault per axis): each test batched as SIMD lanes (the default) and in per-trial
loops, and the sequential tests on block sums (``fdi.block``, ``--blocks``) in lanes
(target of the sequential tests cusum and glr: at most 1.5x the threshold test in lanes).
A row's delay is the median over the trials of the last observer's first isolation of the
faulty robot, after the fault's start.

    python benchmarks/bench_sweep.py [--trials 1000] [--test-trials 200] [--blocks 4,8]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import swarmftc
from swarmftc import Trial, simulate_batch
from swarmftc.sweep import load_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--test-trials", type=int, default=200)
    ap.add_argument("--only-tests", action="store_true", help="only the tests' comparison")
    ap.add_argument("--blocks", default="4", help="fdi.block values for the sequential "
                    "tests in lanes, besides 1 (comma-separated; '' for none)")
    args = ap.parse_args()
    n = args.trials
    if not args.only_tests:
        throughput(n)
    compare_tests(args.test_trials, [int(b) for b in args.blocks.split(",") if b.strip()])


def _median_delay(summaries: list[dict], start: float, robot: int, team: int) -> float:
    """Median over the trials (their ``summary()``) of the last observer's first isolation
    of ``robot`` after ``start`` (s; inf where not every other of the ``team`` robots
    isolated it)."""
    delays = []
    for s in summaries:
        first: dict[int, float] = {}
        for d in s["detections"]:
            if d["robot"] == robot and d["observer"] != robot:
                first.setdefault(d["observer"], d["time"])
        delays.append(max(first.values()) - start if len(first) == team - 1 else np.inf)
    return float(np.median(delays))


def compare_tests(n: int, blocks: list[int]) -> None:
    """The three tests on the same ``n`` trials (compiled first), side by side."""
    sc = swarmftc.load_scenario(PAPER).replace(
        fdi={"design_fault": 0.0141},
        faults=[{"robot": 2, "start": 60.0, "kind": "constant", "value": [0.01, 0.01]}])
    trials = [Trial(seed=20_000 + b) for b in range(n)]
    runs = [(f"{test}, {'lanes' if lanes else 'per-trial loops'}", test, lanes, 1)
            for test in ("threshold", "cusum", "glr") for lanes in (True, False)]
    runs += [(f"{test}, block {b}, lanes", test, True, b) for test in ("cusum", "glr")
             for b in blocks if b != 1]
    print(f"\ntests on the residuals: {n} trials of the paper scenario, 0.01 m/s per axis")
    times = {}
    for label, test, lanes, block in runs:
        one = sc.replace(fdi={"test": test, "block": block})
        simulate_batch(one, trials[:4], record_every=1000, residuals=False, lanes=lanes)
        t0 = time.perf_counter()
        res = simulate_batch(one, trials, record_every=1000, residuals=False, lanes=lanes)
        times[label] = time.perf_counter() - t0
        summaries = [r.summary() for r in res]
        found = sum(s["detections"] != [] for s in summaries)
        base = times["threshold, lanes"]
        print(f"{label:28s} {times[label]:7.2f} s  ({times[label] / n * 1e3:6.1f} ms/trial; "
              f"{times[label] / base:5.2f}x the lanes)  detected in {found}/{n}, median "
              f"delay {_median_delay(summaries, 60.0, 2, len(sc.team.ids)):.2f} s")


def throughput(n: int) -> None:
    sc = swarmftc.load_scenario(PAPER)
    trials = [Trial(seed=10_000 + b) for b in range(n)]
    simulate_batch(sc, trials[:8], record_every=100, residuals=False)  # compile / warm up
    print(f"swarmftc sweep benchmark: {n} trials of the paper scenario (120 s, 100 Hz)\n")

    t0 = time.perf_counter()
    res = simulate_batch(sc, trials, record_every=100, residuals=False)
    t_batch = time.perf_counter() - t0
    worst = max(r.measured_delay() for r in res)
    print(f"batched, one process:         {t_batch:7.2f} s  ({t_batch / n * 1e3:.1f} ms/trial;"
          f" target < 20 s)   worst delay {worst:.2f} s")

    one = sc.replace(sim={"record_every": 100, "record_estimates": False})
    t0 = time.perf_counter()
    for t in trials:
        swarmftc.simulate(one.replace(sim={"seed": t.seed}))
    t_one = time.perf_counter() - t0
    print(f"one by one, one process:      {t_one:7.2f} s  ({t_one / n * 1e3:.1f} ms/trial)"
          f"   speed-up of the batch {t_one / t_batch:5.1f}x (target >= 10x)")

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "sweep.toml").write_text(f'base = "{PAPER}"\ntrials = {n}\nseed = 1\n'
                                        f"chunk = {max(1, n // 8)}\nrecord_every = 100\n")
        spec = load_sweep(tmp / "sweep.toml")
        t0 = time.perf_counter()
        run_sweep(spec, tmp / "pool", workers=2)
        t_pool = time.perf_counter() - t0
        print(f"sweep, local pool of 2:       {t_pool:7.2f} s  (process start and compile "
              "included)")
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            print("sweep, Dask: dask[distributed] not installed")
            return
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          host="127.0.0.1", dashboard_address=None) as cluster, \
                Client(cluster) as client:
            client.wait_for_workers(2)
            t0 = time.perf_counter()
            run_sweep(spec, tmp / "dask", scheduler=cluster.scheduler_address)
            t_dask = time.perf_counter() - t0
        print(f"sweep, local Dask cluster 2:  {t_dask:7.2f} s  (2 worker processes, 1 thread "
              "each; compile in the workers included)")


if __name__ == "__main__":
    main()
