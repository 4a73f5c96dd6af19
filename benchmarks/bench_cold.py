"""What a fresh install waits for: numba compiling the kernels into an empty cache.

Prints, in a process of its own whose numba cache starts empty (``NUMBA_CACHE_DIR`` in a
temporary directory; the checkout's cache is not touched), the time of each first use in
the order a new user meets them, then the same again in a second process on that cache
(what every later run pays: loading the compiled code):

- ``import swarmftc`` and the paper scenario's design,
- one run of the paper scenario (``swarmftc run``: the team loop),
- a batch of 8 trials (the SIMD lanes) and the same in per-trial loops (``lanes=False``),
- a batch with ``fdi.test = "cusum"`` and one with ``"glr"`` (SIMD lanes: every test
  shares the lanes' compilation, so these load what the threshold test compiled),
- one robot's period (``swarmftc launch`` compiles it once before it starts the robots),
- a run of 300 robots (``scenarios/swarm_1000.toml`` at that size, 2 s, no fault; its
  design included): one trial of 256 robots or more runs the threaded team loop.

    python benchmarks/bench_cold.py [--warm]

``--warm``: only the second process, on the checkout's own cache (no compilation if the
suite or a run has filled it: what ``tests/test_benchmarks_run.py`` runs). The suite's
warm-up (``tests/conftest.py``) runs these stages into the checkout's cache before its
tests, in two processes at once (:data:`WARM_PARTS`).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
SWARM = ROOT / "scenarios" / "swarm_1000.toml"


# the first uses after the design, in order (numbered from 1 for ``--only``)
USES = ("one run of the paper scenario", "a batch of 8 trials, SIMD lanes",
        "the same, per-trial loops", 'the same with fdi.test = "cusum"',
        'the same with fdi.test = "glr"', "one robot's period (launch's kernels)",
        "300 robots, 2 s (threaded team loop, design)")
# the warm-up before the suite (tests/conftest.py) runs them in two processes at once, split
# so that each takes about as long; the SIMD lanes' uses together (the tests on the
# residuals load what the lanes compiled)
WARM_PARTS = ("1,3,7", "2,4,5,6")


def stages(only: set[int] | None = None) -> None:
    """The design, then the first uses :data:`USES`, timed one after another in this
    process (printed as they end); ``only``: the numbers of the uses to run (1 for the
    first), the rest skipped."""
    if only is not None and not only <= set(range(1, len(USES) + 1)):
        raise SystemExit(f"bench_cold: stages {sorted(only)}: valid are 1-{len(USES)}")
    t0 = time.perf_counter()

    def done(label: str, start: float) -> float:
        now = time.perf_counter()
        print(f"  {label:44s} {now - start:7.1f} s", flush=True)
        return now

    import swarmftc
    from swarmftc import Trial, simulate_batch
    from swarmftc.design import TeamDesign
    from swarmftc.runtime.robot_proc import load_kernels

    sc = swarmftc.load_scenario(PAPER)
    design = TeamDesign(sc)
    design.plan()
    t = done("import and the paper scenario's design", t0)
    trials = [Trial(seed=1 + b) for b in range(8)]

    def swarm() -> None:
        swarmftc.simulate(swarmftc.load_scenario(SWARM).replace(
            team={"ids": list(range(1, 301))}, faults=[],
            fdi={"max_detection_delay": 6.0},   # s (no fault to derive it from)
            sim={"duration": 2.0, "record_every": 100, "record_estimates": False}))

    uses = (
        lambda: swarmftc.simulate(sc.replace(sim={"record_every": 100,
                                                  "record_estimates": False})),
        lambda: simulate_batch(sc, trials, record_every=1000, residuals=False),
        lambda: simulate_batch(sc, trials, record_every=1000, residuals=False, lanes=False),
        *[lambda test=test: simulate_batch(sc.replace(fdi={"test": test}), trials,
                                           record_every=1000, residuals=False)
          for test in ("cusum", "glr")],
        lambda: load_kernels(design, 1),
        swarm,
    )
    for number, (label, use) in enumerate(zip(USES, uses, strict=True), 1):
        if only is None or number in only:
            use()
            t = done(label, t)
    done("total", t0)


def run_stages(cache: str | None) -> float:
    """:func:`stages` in a fresh process with numba's cache at ``cache`` (None: the
    checkout's); returns its wall time (s)."""
    env = dict(os.environ)
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = cache
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, __file__, "--stages"], env=env)
    if proc.returncode:
        raise SystemExit(proc.returncode)
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--warm", action="store_true", help="only a process on the checkout's cache")
    ap.add_argument("--stages", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--only", default="", help=argparse.SUPPRESS)   # with --stages: "1,3,7"
    args = ap.parse_args()
    if args.stages:
        try:
            only = {int(x) for x in args.only.split(",")} if args.only else None
        except ValueError:
            ap.error(f"--only {args.only!r}: stage numbers, comma-separated "
                     f"(1-{len(USES)})")
        stages(only)
        return
    if args.warm:
        print("on the checkout's numba cache:")
        wall = run_stages(None)
        print(f"process wall time {wall:.1f} s")
        return
    with tempfile.TemporaryDirectory() as cache:
        print("fresh install (empty numba cache):")
        cold = run_stages(cache)
        print("\nsecond process on that cache:")
        warm = run_stages(cache)
    print(f"\nprocess wall time: fresh {cold:.1f} s, cached {warm:.1f} s "
          f"({cold / warm:.1f}x)")


if __name__ == "__main__":
    main()
