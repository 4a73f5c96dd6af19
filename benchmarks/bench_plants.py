"""Robot models' speed, measured side by side in one run (no timing in unit tests).

Prints trial-steps per second of one batch of the paper scenario (5 robots, fault, resize)
on each plant: the single integrator (SIMD lanes, the default for a batch, and per-trial
loops), the kinematic unicycle stepped inline in the compiled loops (with its command
limit), and the same unicycle stepped from Python after every period (the path a physics
engine takes). Ratios are to the single integrator's default batch (target for the inline
unicycle: >= 0.5x). Each figure is the best of several repetitions taken in turn, so that
a change in the machine's load affects all of them.

    python benchmarks/bench_plants.py [--quick]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import swarmftc
from swarmftc.plants import Unicycle

ROOT = Path(__file__).resolve().parents[1]


class SteppedUnicycle(Unicycle):
    """The kinematic unicycle stepped from Python after each period, not inline."""

    compiled = False


def main(quick: bool = False) -> None:
    trials, duration, repeat = (4, 2.0, 1) if quick else (64, 120.0, 7)
    paper = swarmftc.load_scenario(ROOT / "scenarios" / "paper.toml")
    if quick:  # the fault at 60 s would be after the end
        paper = paper.replace(sim={"duration": duration}, faults=[])
    uni = paper.replace(robot={"model": "unicycle", "heading": "random"})
    batch = [swarmftc.Trial(seed) for seed in range(trials)]
    steps = trials * (round(duration / paper.sim.dt) + 1)
    cases = {
        "single integrator, lanes (default)": lambda: swarmftc.simulate_batch(paper, batch),
        "single integrator, per-trial loops": lambda: swarmftc.simulate_batch(
            paper, batch, lanes=False),
        "unicycle, inline (default)": lambda: swarmftc.simulate_batch(uni, batch),
        "unicycle, stepped from Python": lambda: swarmftc.simulate_batch(
            uni, batch[: max(1, trials // 8)], plant=SteppedUnicycle),
    }
    scale = {k: 1.0 for k in cases}
    scale["unicycle, stepped from Python"] = trials / max(1, trials // 8)  # fewer trials
    for run in cases.values():  # compile
        run()
    best = {k: float("inf") for k in cases}
    for _ in range(repeat):
        for name, run in cases.items():
            t0 = time.perf_counter()
            run()
            best[name] = min(best[name], (time.perf_counter() - t0) * scale[name])
    ref = steps / best["single integrator, lanes (default)"]
    print(f"plants: {trials} trials of the paper scenario ({duration:g} s, 100 Hz, 5 robots)"
          + (" -- QUICK: sizes too small to mean anything" if quick else "") + "\n")
    for name, t in best.items():
        rate = steps / t
        target = "  (target >= 0.5x)" if name == "unicycle, inline (default)" else ""
        print(f"  {name:36s} {rate:12,.0f} trial-steps/s  {rate / ref:6.3f}x{target}")


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
