"""Simulator speed and memory, measured side by side in one run (no timing in unit tests).

Prints: steps per second for N in {5, 20, 100, 1000}; the vectorised simulator's speed-up
over stepping N RobotNodes (N = 5, 20; target >= 30x); the paper scenario's real-time factor
(target >= 2,000x: 120 s simulated in < 60 ms); for N = 1000 one step's time over one
``numpy.copyto`` of the (N, N, n) estimate array, repeated (from the cache) and from memory
(target <= 6); peak memory for N = 1000.

Every time is the best of several repetitions, and each ratio is formed from two timings
taken alternately in the same loop, so that the load on a shared machine affects both.

    python benchmarks/bench_sim.py
"""

from __future__ import annotations

import time
import tracemalloc
from pathlib import Path

import numpy as np

import swarmftc
from swarmftc.design import TeamDesign
from swarmftc.sim.engine import TeamRunner, simulate_team
from swarmftc.sim.nodes import simulate_nodes

ROOT = Path(__file__).resolve().parents[1]


def ring_with_chords(ids):
    m = len(ids)
    return [[ids[p], ids[(p + q) % m]] for q in (1, 2) for p in range(m)]


def team(m: int, duration: float, thresholds: str = "statistical", faults=True,
         record_every: int = 1, spread: float = 0.5) -> TeamDesign:
    ids = list(range(1, m + 1))
    data = {
        "name": f"bench-{m}", "team": {"ids": ids, "dim": 2},
        "graph": {"edges": ring_with_chords(ids)},
        "gains": {"observer": 5.0, "control": 3.0}, "noise": {"std": 0.03},
        "mission": {"centroid": {"kind": "line", "start": [0.0, 0.0], "velocity": [0.02, 0.0]},
                    "formation": {"kind": "polygon", "radius": 0.3 * max(1.0, m / 5)}},
        "initial": {"spread": spread},
        "faults": ([{"robot": 2, "start": duration - 10.0, "kind": "constant",
                     "value": [0.5, 0.5]}] if faults else []),
        "fdi": {"thresholds": thresholds, "max_detection_delay": 3.0,
                **({"constant": 0.2} if thresholds == "constant" else {})},
        "sim": {"duration": duration, "dt": 0.01, "record_every": record_every,
                "record_estimates": record_every == 1},
    }
    return TeamDesign(swarmftc.scenario_from_dict(data))


def best(fn, repeat: int = 5) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def steps_per_second(design: TeamDesign, warm: int, steps: int, repeat: int = 5) -> float:
    """Steps per second of the compiled loop alone (a fresh runner per repetition)."""
    times = []
    for _ in range(repeat):
        runner = TeamRunner(design)
        runner.run(until=warm)
        t0 = time.perf_counter()
        runner.run(until=warm + steps)
        times.append(time.perf_counter() - t0)
    return steps / min(times)


def last_level_cache_bytes() -> int:
    """The largest CPU cache's size in bytes (Linux sysfs; 64 MiB if it cannot be read)."""
    sizes = []
    for f in Path("/sys/devices/system/cpu/cpu0/cache").glob("index*/size"):
        text = f.read_text().strip().upper()
        unit = {"K": 2**10, "M": 2**20, "G": 2**30}.get(text[-1:], 1)
        digits = text.rstrip("KMG")
        if digits.isdigit():
            sizes.append(int(digits) * unit)
    return max(sizes) if sizes else 64 * 2**20


class CacheFlush:
    """Flushes the CPU caches, untimed: writing a buffer four times the largest cache, so
    that what is timed next finds its arrays in memory (how a step finds them once they
    outgrow the cache)."""

    def __init__(self) -> None:
        self.buffer = np.zeros(4 * last_level_cache_bytes() // 8)

    def __call__(self) -> None:
        self.buffer += 1.0


def step_and_copy_times(runner: TeamRunner, start: int, k: int,
                        rounds: int) -> tuple[list[float], list[float], list[float]]:
    """Seconds per step of ``runner`` (run to ``start`` first), per ``numpy.copyto`` of
    its (N, N, n) estimate array repeated (source and destination stay in the caches if
    they fit), and per copy of it from memory (the caches flushed first, untimed, by
    writing a buffer four times the largest cache: how a step finds its arrays once they
    outgrow the cache; at N = 1,000 the estimates, their next period and the input
    integrals alone are 48 MB); ``rounds`` rounds of ``k`` steps, ``k`` copies and one copy
    from memory, taken alternately."""
    d = runner.design
    runner.run(until=start)
    src = np.ones((d.m, d.m, d.dim))
    dst = np.empty_like(src)
    flush = CacheFlush()
    steps, copies, cold = [], [], []
    for r in range(rounds):
        t0 = time.perf_counter()
        runner.run(until=start + (r + 1) * k)
        steps.append((time.perf_counter() - t0) / k)
        t0 = time.perf_counter()
        for _ in range(k):
            np.copyto(dst, src)
        copies.append((time.perf_counter() - t0) / k)
        flush()
        t0 = time.perf_counter()
        np.copyto(dst, src)
        cold.append(time.perf_counter() - t0)
    return steps, copies, cold


def main(quick: bool = False) -> None:
    """``quick``: tiny sizes, to check that the script runs (its numbers mean nothing)."""
    rows = []
    print("swarmftc simulator benchmark (2 cores, best of repetitions)"
          + (" -- QUICK: sizes too small to mean anything" if quick else "") + "\n")
    big = 300 if quick else 1000

    # 1. steps per second, vectorised
    print("steps per second (vectorised, one control period of the whole team):")
    sizes = [(5, "statistical", 20000), (20, "statistical", 5000), (100, "constant", 1000),
             (1000, "constant", 150)]   # N = 1000: 1.2 s per repetition (40 steps: +-4 %)
    if quick:
        sizes = [(5, "statistical", 200), (20, "statistical", 50), (big, "constant", 5)]
    for m, thr, steps in sizes:
        d = team(m, duration=(steps + 20) * 0.01, thresholds=thr, faults=False,
                 record_every=steps + 20, spread=0.0 if thr == "constant" else 0.5)
        steps_per_second(d, 5, 10, repeat=1)  # compile / warm up
        sps = steps_per_second(d, 10, steps, repeat=1 if quick else 5)
        print(f"  N = {m:5d}  {sps:12,.0f} steps/s   ({sps * 0.01:10,.1f} x real time at 100 Hz)")
        rows.append((f"steps/s N={m}", sps))

    # 2. vectorised vs RobotNodes
    print("\nvectorised simulator vs stepping N RobotNodes (same scenario, same noise):")
    for m in (5,) if quick else (5, 20):
        d = team(m, duration=40.0 if m == 5 else 45.0)   # fault once thresholds settled
        res = simulate_team(d).summary()
        assert not res["false_alarms"] and res["final"]["team"] == [i for i in d.ids if i != 2]
        simulate_nodes(team(m, duration=1.0, faults=False))
        if quick:
            d = team(m, duration=1.0, faults=False)
        t_vec = best(lambda d=d: simulate_team(d), 1 if quick else 5)
        t_nodes = best(lambda d=d: simulate_nodes(d), 1 if (m == 20 or quick) else 2)
        print(f"  N = {m:3d}  vectorised {t_vec * 1e3:8.1f} ms   nodes {t_nodes * 1e3:9.1f} ms"
              f"   speed-up {t_nodes / t_vec:7.1f}x  (target >= 30x)")
        rows.append((f"speed-up N={m}", t_nodes / t_vec))

    # 3. the paper scenario end to end
    paper = ROOT / "scenarios" / "paper.toml"
    swarmftc.simulate(swarmftc.load_scenario(paper))
    t_all = best(lambda: swarmftc.simulate(swarmftc.load_scenario(paper)), 1 if quick else 7)
    d = TeamDesign(swarmftc.load_scenario(paper))
    simulate_team(d)
    t_loop = best(lambda: simulate_team(d), 1 if quick else 7)
    print("\npaper scenario (120 s at 100 Hz, 5 robots, fault, resize):")
    print(f"  load + design + simulate {t_all * 1e3:7.1f} ms  -> real-time factor "
          f"{120.0 / t_all:8,.0f}x  (target >= 2,000x, < 60 ms)")
    print(f"  simulate with design cached {t_loop * 1e3:5.1f} ms  -> {120.0 / t_loop:8,.0f}x")
    rows.append(("paper real-time factor", 120.0 / t_all))

    # 4. N = 1000: one step vs one copyto of the (N, N, n) estimates
    m = big
    d = team(m, duration=2.0, thresholds="constant", faults=False, record_every=200,
             spread=0.0)
    step_times, copy_times, cold_times = step_and_copy_times(TeamRunner(d), 5, 10,
                                                             2 if quick else 12)
    src = np.ones((m, m, 2))   # the estimate array's size, for the memory line below
    ratio_best = min(step_times) / min(copy_times)
    ratio_median = float(np.median(np.array(step_times) / np.array(copy_times)))
    ratio_cold = min(step_times) / min(cold_times)
    print(f"\nN = {m}: one step {min(step_times) * 1e3:.2f} ms, one copyto of the "
          f"({m}, {m}, 2) estimates {min(copy_times) * 1e3:.2f} ms (repeated: from the "
          f"cache), {min(cold_times) * 1e3:.2f} ms from memory")
    print(f"  step / copyto: best {ratio_best:.2f}, median of paired rounds {ratio_median:.2f}"
          f"; step / copyto from memory: best {ratio_cold:.2f}  (target <= 6)")
    rows.append((f"N={m} step/copyto", ratio_best))
    rows.append((f"N={m} step/copyto from memory", ratio_cold))

    # 5. peak memory for N = 1000
    tracemalloc.start()
    d = team(m, duration=0.5, thresholds="constant", faults=False, record_every=50,
             spread=0.0)
    runner = TeamRunner(d)
    runner.run()
    runner.result()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(f"\nN = {m} peak memory (tracemalloc, design + 50 steps + result): "
          f"{peak / 2**20:.0f} MiB = {peak / src.nbytes:.1f} x the estimate array "
          f"({src.nbytes / 2**20:.0f} MiB)")


if __name__ == "__main__":
    import sys

    main(quick="--quick" in sys.argv)
