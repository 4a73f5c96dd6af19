"""One step at N = 1,000 beside a minimal kernel of its traffic in two loop orders (issue
14's target: one step <= 3 copies of the (N, N, n) estimate array).

The minimal kernel does per observer ``i`` and robot ``k`` only what every period must:
sum the in-neighbours' messages ``yh[j, k]`` (the step's graph, as CSR), the residual and
its norm, the command, the next estimate and the input integral, and the threshold
comparison against a steady and a decaying row (a constant-threshold step reads neither:
the kernel is then a little more than that step must do). It runs in two orders:

- rows: observer by observer, as the simulator does (``prange`` over observers);
- tiles: robot columns in tiles of ``--tile``, every observer within a tile, so that each
  message's tile would be read from memory once (a tile of the estimates, ``N x tile x
  n``, is 512 KiB at N = 1,000 and the default tile of 32: half this machine's L2).

Both orders are checked equal, then timed against the simulator's own step (bench_sim's
team: ring with chords, constant thresholds) and one ``numpy.copyto`` of the estimate
array from memory (caches flushed first), all alternately in one loop, best of
``--rounds``. The question it answers: does reading each message's tile from memory once
(the tiled order) beat the simulator's order? On this machine it does not (the row-major
estimates make a tile ``N`` short strided pieces; see docs/performance.md).

    python benchmarks/bench_step_order.py
    python benchmarks/bench_step_order.py --quick     # tiny: checks that it runs
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit, prange

from bench_sim import CacheFlush, team  # (benchmarks/ is the script's path)
from swarmftc.core.observer import command
from swarmftc.sim.engine import TeamRunner


@njit(inline="always")
def _pair(yh, nxt, ui, rn, steady, decay, xd, meas, ptr, idx, i, k, factor):
    """Observer ``i`` about robot ``k``: 1 if its residual norm is over its threshold."""
    lo, hi = ptr[i], ptr[i + 1]
    c = float(hi - lo)
    sq = 0.0
    for a in range(yh.shape[2]):
        acc = 0.0
        for jj in range(lo, hi):
            acc += yh[idx[jj], k, a]
        own = yh[i, k, a]
        r = acc - c * own
        if k == i:
            r += meas[i, a] - own
        uh = command(0.02, 3.0, xd[k, a], own + ui[i, k, a])   # eq. 12
        nxt[i, k, a] = own + 0.05 * r
        ui[i, k, a] += 0.01 * uh
        sq += r * r
    v = np.sqrt(sq)
    rn[i, k] = v
    return 1 if v > steady[i, k] + decay[i, k] * factor else 0


@njit(parallel=True, cache=True)
def minimal_rows(yh, nxt, ui, rn, steady, decay, xd, meas, ptr, idx, over):
    """The minimal step observer by observer; ``over`` (N,): residuals over threshold."""
    for i in prange(yh.shape[0]):
        c = 0
        for k in range(yh.shape[1]):
            c += _pair(yh, nxt, ui, rn, steady, decay, xd, meas, ptr, idx, i, k, 0.5)
        over[i] = c


@njit(parallel=True, cache=True)
def minimal_tiles(yh, nxt, ui, rn, steady, decay, xd, meas, ptr, idx, over, tile):
    """The minimal step by tiles of ``tile`` robot columns, every observer in each."""
    m = yh.shape[1]
    tiles = (m + tile - 1) // tile
    part = np.zeros((tiles, yh.shape[0]), np.int64)
    for t in prange(tiles):
        for i in range(yh.shape[0]):
            c = 0
            for k in range(t * tile, min(m, (t + 1) * tile)):
                c += _pair(yh, nxt, ui, rn, steady, decay, xd, meas, ptr, idx, i, k, 0.5)
            part[t, i] = c
    for i in range(yh.shape[0]):
        over[i] = part[:, i].sum()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1000)
    ap.add_argument("--tile", type=int, default=32)
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--quick", action="store_true", help="tiny sizes: checks that it runs")
    args = ap.parse_args()
    m, rounds = (200, 2) if args.quick else (args.size, args.rounds)
    k = 10   # consecutive periods per timing (each kernel's first finds the caches flushed)
    steps = (rounds + 2) * k
    design = team(m, duration=steps * 0.01, thresholds="constant", faults=False,
                  record_every=steps, spread=0.0)
    ptr, idx = design.nbr_ptr.astype(np.int64), design.nbr_idx.astype(np.int64)
    rng = np.random.default_rng(1)
    n = design.dim
    yh, ui = rng.normal(size=(m, m, n)), rng.normal(size=(m, m, n))
    nxt, rn = np.empty_like(yh), np.empty((m, m))
    steady, decay = np.abs(rng.normal(size=(m, m))) + 5.0, np.abs(rng.normal(size=(m, m)))
    xd, meas = rng.normal(size=(m, n)), rng.normal(size=(m, n))
    over_rows, over_tiles = np.empty(m, np.int64), np.empty(m, np.int64)
    const = (steady, decay, xd, meas, ptr, idx)

    # the two orders compute the same (the input integrals advance with each call: reset)
    ui0 = ui.copy()
    minimal_rows(yh, nxt, ui, rn, *const, over_rows)
    rows_out = (nxt.copy(), rn.copy(), ui.copy())
    ui[...] = ui0
    minimal_tiles(yh, nxt, ui, rn, *const, over_tiles, args.tile)
    assert (over_rows == over_tiles).all()
    for a, b in zip(rows_out, (nxt, rn, ui)):
        assert np.array_equal(a, b), "the tiled order computed something else"

    runner = TeamRunner(design)
    runner.run(until=5)
    src, dst = np.ones((m, m, n)), np.empty((m, m, n))
    flush = CacheFlush()

    def minimal(order) -> float:
        nonlocal yh, nxt
        flush()
        t0 = time.perf_counter()
        for _ in range(k):
            if order == "rows":
                minimal_rows(yh, nxt, ui, rn, *const, over_rows)
            else:
                minimal_tiles(yh, nxt, ui, rn, *const, over_tiles, args.tile)
            yh, nxt = nxt, yh
        return (time.perf_counter() - t0) / k

    times: dict[str, list[float]] = {"step": [], "rows": [], "tiles": [], "copy": []}
    at = 5
    for _ in range(rounds):
        flush()
        t0 = time.perf_counter()
        runner.run(until=at + k)
        times["step"].append((time.perf_counter() - t0) / k)
        at += k
        times["rows"].append(minimal("rows"))
        times["tiles"].append(minimal("tiles"))
        flush()
        t0 = time.perf_counter()
        np.copyto(dst, src)
        times["copy"].append(time.perf_counter() - t0)
    copy = min(times["copy"])
    print(f"N = {m}, in-degree {np.diff(ptr).mean():.2f}, best of {rounds} rounds of {k} "
          f"periods" + (" -- QUICK: sizes too small to mean anything" if args.quick else ""))
    print(f"  one copyto of the ({m}, {m}, {n}) estimates from memory: {copy * 1e3:.2f} ms")
    for name, label in (("step", "the simulator's step (constant thresholds)"),
                        ("rows", "minimal kernel, observer by observer"),
                        ("tiles", f"minimal kernel, tiles of {args.tile} columns")):
        t = min(times[name])
        print(f"  {label:46s} {t * 1e3:7.2f} ms = {t / copy:5.2f} copies (target <= 3)")


if __name__ == "__main__":
    main()
