"""One step at N = 1,000 beside a minimal kernel of its work in several loop orders and
layouts (issue 14's target: one step <= 3 copies of the (N, N, n) estimate array).

The minimal kernel does per observer ``i`` and robot ``k`` only what every period must:
sum the in-neighbours' messages ``yh[j, k]`` (the step's graph, as CSR), the residual and
its norm, the command, the next estimate and the input integral, and the threshold
comparison against a steady and a decaying row (a constant-threshold step reads neither:
the kernel is then a little more than that step must do). It runs as:

- rows: observer by observer, as the simulator does (``prange`` over observers), one
  robot at a time with all its work;
- streams: observer by observer, the neighbours' rows summed as whole-row streams, one
  at a time, then one pass over the robots with all their work;
- passes: the simulator's order: the messages summed as streams three per pass, and the
  robot pass split into branch-free passes over the row (the residuals, the next
  estimates and integrals, the squared norms, the norms and comparisons), each a plain
  loop that vectorises;
- float32: passes on a float32 state (estimates, integrals, norms, thresholds): what a
  smaller state would save (close to the float64 step, not equal, not checked equal);
- tiles: robot columns in tiles of ``--tile``, every observer within a tile, so that each
  message's tile would be read from memory once;
- columns: the arrays stored column-major ([robot, observer]), column by column, each
  column's messages (``N x n``) in L1 while every observer reads them.

All but float32 are checked equal, bit for bit, then timed against the simulator's own
step (constant thresholds; ``--graph``: bench_sim's ring with chords, or bench_scale's
random graph) and one ``numpy.copyto`` of the estimate array from memory (caches flushed
first), all alternately in one loop, best of ``--rounds``. What it shows on this machine
(docs/performance.md): on the ring, whose messages stay in the caches, the step is bound by
its arithmetic and the passes come under 3 copies (tiles and columns are slower); on the
random graph every message comes from memory, and only the float32 state comes under 3.

    python benchmarks/bench_step_order.py
    python benchmarks/bench_step_order.py --graph random   # bench_scale's graph
    python benchmarks/bench_step_order.py --quick     # tiny: checks that it runs
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit, prange

import swarmftc
from bench_scale import scenario_dict
from bench_sim import CacheFlush, team  # (benchmarks/ is the script's path)
from swarmftc.core.observer import command
from swarmftc.design import TeamDesign
from swarmftc.sim.engine import TeamRunner


@njit(inline="always")
def _axis(acc, yh, nxt, ui, meas, xd, c, i, k, a):
    """Observer ``i`` about robot ``k`` on axis ``a``, given its in-neighbours' sum ``acc``
    of ``c`` messages: the residual, command, next estimate and input integral; returns the
    residual's square."""
    own = yh[i, k, a]
    r = acc - c * own
    if k == i:
        r += meas[i, a] - own
    uh = command(0.02, 3.0, xd[k, a], own + ui[i, k, a])   # eq. 12
    nxt[i, k, a] = own + 0.05 * r
    ui[i, k, a] += 0.01 * uh
    return r * r


@njit(inline="always")
def _over(sq, rn, steady, decay, i, k, factor):
    """The residual norm from its square ``sq``, stored; 1 if over its threshold."""
    v = np.sqrt(sq)
    rn[i, k] = v
    return 1 if v > steady[i, k] + decay[i, k] * factor else 0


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
        sq += _axis(acc, yh, nxt, ui, meas, xd, c, i, k, a)
    return _over(sq, rn, steady, decay, i, k, factor)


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


@njit(parallel=True, cache=True)
def minimal_columns(yh, nxt, ui, rn, steady, decay, xd, meas, ptr, idx, over, tile):
    """The minimal step robot column by column (tiles of ``tile`` columns over the
    threads), every observer within a column; the arrays are views [observer, robot] of
    column-major stores [robot, observer], so that a column's messages (``N x n``) stay
    in L1 while every observer reads them."""
    m = yh.shape[1]
    tiles = (m + tile - 1) // tile
    part = np.zeros((tiles, yh.shape[0]), np.int64)
    for t in prange(tiles):
        for k in range(t * tile, min(m, (t + 1) * tile)):
            for i in range(yh.shape[0]):
                part[t, i] += _pair(yh, nxt, ui, rn, steady, decay, xd, meas, ptr, idx, i, k,
                                    0.5)
    for i in range(yh.shape[0]):
        over[i] = part[:, i].sum()


@njit(parallel=True, cache=True)
def minimal_streams(yh, nxt, ui, rn, steady, decay, xd, meas, ptr, idx, over, chunks):
    """The minimal step observer by observer, as the simulator's step is written: the
    in-neighbours' messages summed as whole rows (``N x n`` streams, which vectorise), then
    one pass over the robots; ``chunks`` blocks of observers over the threads, each with
    its own row of sums."""
    N, m, n = yh.shape
    for t in prange(chunks):
        acc = np.empty((m, n))
        for i in range(t * N // chunks, (t + 1) * N // chunks):
            lo, hi = ptr[i], ptr[i + 1]
            acc[:, :] = 0.0
            for jj in range(lo, hi):
                j = idx[jj]
                for k in range(m):
                    for a in range(n):
                        acc[k, a] += yh[j, k, a]
            c = float(hi - lo)
            count = 0
            for k in range(m):
                sq = 0.0
                for a in range(n):
                    sq += _axis(acc[k, a], yh, nxt, ui, meas, xd, c, i, k, a)
                count += _over(sq, rn, steady, decay, i, k, 0.5)
            over[i] = count


@njit(parallel=True, cache=True)
def minimal_passes(yh, nxt, ui, rn, steady, decay, xd, meas, ptr, idx, over, chunks):
    """:func:`minimal_streams` with the messages summed three per pass (the same sums in
    the same order) and the robot pass split into passes without branches, each
    a plain loop that vectorises: the residuals over the flattened ``m n`` row (the
    measurement term after, on the observer's own entry), the next estimates and input
    integrals, then the squared norms axis by axis and the norms and comparisons."""
    N, m, n = yh.shape
    for t in prange(chunks):
        acc = np.empty((m, n), yh.dtype)
        r = np.empty((m, n), yh.dtype)
        sq = np.empty(m, yh.dtype)
        acc1, r1 = acc.reshape(m * n), r.reshape(m * n)
        xd1 = xd.reshape(m * n)
        for i in range(t * N // chunks, (t + 1) * N // chunks):
            lo, hi = ptr[i], ptr[i + 1]
            acc[:, :] = 0.0
            jj = lo
            while hi - jj >= 3:   # three messages per pass, as the simulator's step
                ya, yb = yh[idx[jj]].reshape(m * n), yh[idx[jj + 1]].reshape(m * n)
                yc = yh[idx[jj + 2]].reshape(m * n)
                for q in range(m * n):
                    acc1[q] = ((acc1[q] + ya[q]) + yb[q]) + yc[q]
                jj += 3
            if hi - jj == 2:
                ya, yb = yh[idx[jj]].reshape(m * n), yh[idx[jj + 1]].reshape(m * n)
                for q in range(m * n):
                    acc1[q] = (acc1[q] + ya[q]) + yb[q]
            elif hi - jj == 1:
                ya = yh[idx[jj]].reshape(m * n)
                for q in range(m * n):
                    acc1[q] += ya[q]
            c = float(hi - lo)
            own, nx, u = yh[i].reshape(m * n), nxt[i].reshape(m * n), ui[i].reshape(m * n)
            for q in range(m * n):
                r1[q] = acc1[q] - c * own[q]
            for a in range(n):
                r[i, a] += meas[i, a] - yh[i, i, a]
            for q in range(m * n):
                uh = command(0.02, 3.0, xd1[q], own[q] + u[q])   # eq. 12
                nx[q] = own[q] + 0.05 * r1[q]
                u[q] += 0.01 * uh
            sq[:] = 0.0
            for a in range(n):
                for k in range(m):
                    sq[k] += r[k, a] * r[k, a]
            count = 0
            rn_i, st, de = rn[i], steady[i], decay[i]
            for k in range(m):
                v = np.sqrt(sq[k])
                rn_i[k] = v
                count += 1 if v > st[k] + de[k] * 0.5 else 0
            over[i] = count


def column_major(a: np.ndarray) -> np.ndarray:
    """A view [observer, robot, ...] of a copy of ``a`` stored [robot, observer, ...]."""
    return np.ascontiguousarray(np.swapaxes(a, 0, 1)).swapaxes(0, 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1000)
    ap.add_argument("--tile", type=int, default=32)
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--graph", choices=["ring", "random"], default="ring",
                    help="ring with chords (bench_sim's), or bench_scale's random graph "
                         "(mean in-degree 3): its messages are not in the caches")
    ap.add_argument("--quick", action="store_true", help="tiny sizes: checks that it runs")
    args = ap.parse_args()
    m, rounds = (200, 2) if args.quick else (args.size, args.rounds)
    k = 10   # consecutive periods per timing (each kernel's first finds the caches flushed)
    steps = (rounds + 2) * k
    if args.graph == "random":   # bench_scale's graph, constant thresholds, no fault
        data = scenario_dict(m, steps * 0.01)
        data.update(faults=[], fdi={"thresholds": "constant", "constant": 0.2,
                                          "max_detection_delay": 3.0},
                    initial={"spread": 0.0})
        data["sim"].update(record_every=steps)
        design = TeamDesign(swarmftc.scenario_from_dict(data))
    else:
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
    over_streams, over_passes = np.empty(m, np.int64), np.empty(m, np.int64)

    def same(order: str, kernel, over: np.ndarray, extra: int) -> None:
        """``kernel`` from the same state computes what minimal_rows did, bit for bit."""
        ui[...] = ui0
        kernel(yh, nxt, ui, rn, *const, over, extra)
        assert (over_rows == over).all(), f"the {order} counted other residuals"
        for a, b in zip(rows_out, (nxt, rn, ui)):
            assert np.array_equal(a, b), f"the {order} computed something else"

    same("tiled order", minimal_tiles, over_tiles, args.tile)
    same("streamed order", minimal_streams, over_streams, 16)
    same("passes", minimal_passes, over_passes, 16)
    # the same step on a float32 state (estimates, input integrals, norms, thresholds):
    # what a smaller state would save (close to the float64 step, not equal)
    single = [x.astype(np.float32) for x in (yh, nxt, ui0, rn, steady, decay, xd, meas)]
    yh32, nxt32, ui32, rn32 = single[:4]
    const32 = (*single[4:], ptr, idx)
    over_32 = np.empty(m, np.int64)
    minimal_passes(yh32, nxt32, ui32, rn32, *const32, over_32, 16)
    assert np.allclose(nxt32, rows_out[0], rtol=1e-4, atol=1e-5), "float32 step: not close"
    # the column-major store: the same arrays, transposed in memory
    yhc, nxtc, uic, rnc = (column_major(x) for x in (yh, nxt, ui0, rn))
    constc = (column_major(steady), column_major(decay), xd, meas, ptr, idx)
    over_cols = np.empty(m, np.int64)
    minimal_columns(yhc, nxtc, uic, rnc, *constc, over_cols, args.tile)
    assert (over_rows == over_cols).all()
    for a, b in zip(rows_out, (nxtc, rnc, uic)):
        assert np.array_equal(a, b), "the column order computed something else"

    runner = TeamRunner(design)
    runner.run(until=5)
    src, dst = np.ones((m, m, n)), np.empty((m, m, n))
    flush = CacheFlush()

    def minimal(order) -> float:
        nonlocal yh, nxt, yhc, nxtc, yh32, nxt32
        flush()
        t0 = time.perf_counter()
        for _ in range(k):
            if order == "rows":
                minimal_rows(yh, nxt, ui, rn, *const, over_rows)
            elif order == "streams":
                minimal_streams(yh, nxt, ui, rn, *const, over_streams, 16)
            elif order == "passes":
                minimal_passes(yh, nxt, ui, rn, *const, over_passes, 16)
            elif order == "float32":
                minimal_passes(yh32, nxt32, ui32, rn32, *const32, over_32, 16)
            elif order == "tiles":
                minimal_tiles(yh, nxt, ui, rn, *const, over_tiles, args.tile)
            else:
                minimal_columns(yhc, nxtc, uic, rnc, *constc, over_cols, args.tile)
            if order == "columns":
                yhc, nxtc = nxtc, yhc
            elif order == "float32":
                yh32, nxt32 = nxt32, yh32
            else:
                yh, nxt = nxt, yh
        return (time.perf_counter() - t0) / k

    times: dict[str, list[float]] = {name: [] for name in (
        "step", "rows", "streams", "passes", "float32", "tiles", "columns", "copy")}
    at = 5
    for _ in range(rounds):
        flush()
        t0 = time.perf_counter()
        runner.run(until=at + k)
        times["step"].append((time.perf_counter() - t0) / k)
        at += k
        times["rows"].append(minimal("rows"))
        times["streams"].append(minimal("streams"))
        times["passes"].append(minimal("passes"))
        times["float32"].append(minimal("float32"))
        times["tiles"].append(minimal("tiles"))
        times["columns"].append(minimal("columns"))
        flush()
        t0 = time.perf_counter()
        np.copyto(dst, src)
        times["copy"].append(time.perf_counter() - t0)
    copy = min(times["copy"])
    print(f"N = {m}, {args.graph} graph, in-degree {np.diff(ptr).mean():.2f}, best of "
          f"{rounds} rounds of {k} periods"
          + (" -- QUICK: sizes too small to mean anything" if args.quick else ""))
    print(f"  one copyto of the ({m}, {m}, {n}) estimates from memory: {copy * 1e3:.2f} ms")
    for name, label in (("step", "the simulator's step (constant thresholds)"),
                        ("rows", "minimal kernel, observer by observer"),
                        ("streams", "minimal kernel, by observer, rows as streams"),
                        ("passes", "3 messages a pass, passes that vectorise"),
                        ("float32", "passes on a float32 state (not equal)"),
                        ("tiles", f"minimal kernel, tiles of {args.tile} columns"),
                        ("columns", "minimal kernel, column-major, column by column")):
        t = min(times[name])
        print(f"  {label:46s} {t * 1e3:7.2f} ms = {t / copy:5.2f} copies (target <= 3)")


if __name__ == "__main__":
    main()
