"""Discrete error dynamics of the distributed observer (MATH.md, "Error dynamics").

For a fixed robot ``k`` stack every observer's error about it, ``z_k = y_k - yh[:, k]``
(m,). One Euler step of the observer (eq. 6 at period ``dt``) gives

    z_k(s+1) = F_k z_k(s) - dt k_o e_k eta_k(s) + dt 1 phi_k(s),   F_k = I - dt k_o A_k,
    r[:, k](s) = A_k z_k(s) + e_k eta_k(s),                        A_k = L + e_k e_k^T.

All functions act on every ``k`` at once: column ``k`` of an (m, m) array ``V`` is a
vector of the ``k`` problem, so ``A_k`` is applied as ``L @ V + diag(diag(V))`` (in
O(m nnz) by :func:`_a_times`).
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import numpy as np
from numba import njit

from ..errors import DesignError
from .envelope import Decay, decay_at, tail_factor
from .links import delivered


def a_matrix(lap: np.ndarray, k: int) -> np.ndarray:
    """``A_k = L + e_k e_k^T`` (m, m) as a dense matrix."""
    a = lap.copy()
    a[k, k] += 1.0
    return a


DENSE_EIGEN_LIMIT = 50   # largest team whose A_k are eigensolved densely (m solves of m^3)
PERRON_TIGHTNESS = 1e-2   # relative accuracy of a larger team's bound on the slowest mode


def spectral_abscissa(lap: np.ndarray) -> float:
    """``min_k min Re eig(A_k)`` (1/s per unit gain); positive iff all ``-A_k`` are Hurwitz.

    Dense eigenvalues up to :data:`DENSE_EIGEN_LIMIT` robots. Above, a certified lower bound
    within :data:`PERRON_TIGHTNESS` (relative) in ``O(m nnz)`` per step: with
    ``c = 1 / (d_max + 1)`` every ``F = I - c A_k`` is nonnegative and irreducible, so its
    Perron root ``rho`` bounds every ``|1 - c mu|`` and ``min Re mu = (1 - rho) / c``; the
    power iteration ``W[s] = F^s A_k 1 >= 0`` gives ``rho <= max_i W[s]_i / W[s-1]_i``
    (Collatz-Wielandt) for every column at once.
    """
    m = lap.shape[0]
    if m <= DENSE_EIGEN_LIMIT:
        return float(min(np.linalg.eigvals(a_matrix(lap, k)).real.min() for k in range(m)))
    c = 1.0 / (float(np.max(np.diag(lap))) + 1.0)
    _, _, _, _, rate, status = _initial_envelope(
        *_csr(lap), c, 0.0, 1, MAX_RESPONSE_STEPS, PERRON_TIGHTNESS, np.inf, True,
        np.ones((m, m)))
    if status != 2:
        raise DesignError(f"the slowest observer mode of a {m}-robot team did not settle in "
                          f"{MAX_RESPONSE_STEPS} steps of the power iteration")
    return (1.0 - rate) / c


def max_stable_dt(lap: np.ndarray, ko: float) -> float:
    """Largest ``dt`` (s) for which every ``F_k`` has spectral radius below 1 (strict).

    ``|1 - dt k_o mu| < 1`` for an eigenvalue ``mu`` of ``A_k`` iff ``dt < 2 Re mu / (k_o |mu|^2)``.
    """
    m = lap.shape[0]
    best = np.inf
    for k in range(m):
        mu = np.linalg.eigvals(a_matrix(lap, k))
        if np.any(mu.real <= 0):
            return 0.0
        best = min(best, float(np.min(2.0 * mu.real / (ko * np.abs(mu) ** 2))))
    return best


def gershgorin_dt(lap: np.ndarray, ko: float) -> float:
    """``dt`` (s) with ``dt k_o (d_max + 1) = 1``: sufficient for stability (Gershgorin)."""
    return 1.0 / (ko * (float(np.max(np.diag(lap))) + 1.0))


class LapCSR(NamedTuple):
    """A Laplacian as the compiled recursions take it: in-degrees (m,), in-neighbour CSR
    ptr (m + 1,) and idx (nnz,)."""

    deg: np.ndarray
    ptr: np.ndarray
    idx: np.ndarray


def _csr(lap: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """In-degrees (m,) and in-neighbour CSR (ptr, idx) of a dense Laplacian."""
    # a writable copy: np.diag's view is read-only, for which the kernels compile again
    deg = np.diag(lap).astype(np.float64)
    rows, cols = np.nonzero(lap - np.diag(np.diag(lap)))
    ptr = np.zeros(lap.shape[0] + 1, dtype=np.int64)
    np.add.at(ptr, rows + 1, 1)
    return deg, np.cumsum(ptr), cols.astype(np.int64)


@njit(cache=True)
def _a_times_cols(deg, ptr, idx, cols, v, out):  # pragma: no cover - compiled
    """out[:, c] = A_k v[:, c] with k = cols[c] (:func:`_a_times` on some columns)."""
    m = v.shape[0]
    nc = v.shape[1]
    for i in range(m):
        for c in range(nc):
            out[i, c] = deg[i] * v[i, c]
        for jj in range(ptr[i], ptr[i + 1]):
            j = idx[jj]
            for c in range(nc):
                out[i, c] -= v[j, c]
    for c in range(nc):
        out[cols[c], c] += v[cols[c], c]


@njit(cache=True)
def _a_times(deg, ptr, idx, v, out):  # pragma: no cover - compiled
    """out[:, k] = A_k v[:, k] for a Laplacian given as in-degrees and CSR; O(m nnz)."""
    _a_times_cols(deg, ptr, idx, np.arange(v.shape[1]), v, out)


TAIL_TIGHTNESS = 1e-4   # a tail W[s] r^t is taken once it overstates W by at most this much


def nonnegative_steps(lap: np.ndarray, ko: float, dt: float) -> bool:
    """True when every ``F_k = I - dt k_o A_k`` is elementwise nonnegative
    (``dt k_o (d_i + 1) <= 1``): then the error responses stay nonnegative and a geometric
    tail of them is certified (:func:`initial_response`, :func:`residual_variance`)."""
    return bool(dt * ko * (float(np.max(np.diag(lap))) + 1.0) <= 1.0)


@njit(cache=True, nogil=True)
def _initial_envelope(deg, ptr, idx, dt_ko, tol, rows_max, max_steps, tight, span,
                      tail_ok, v0):  # pragma: no cover - compiled
    """Rows ``W[s] = A_k F_k^s v0[:, k]`` (see :func:`initial_response`; ``v0`` (m, m) >= 0,
    all ones there). Returns (table, start, end, base, rate, status): status 0 exact (every
    row stored, the last under ``tol``), 1 cut at ``max_steps``, 2 a geometric tail from
    ``start``, 3 out of rows."""
    m = deg.shape[0]
    v = v0.copy()
    w = np.empty((m, m))
    prev = np.zeros((m, m))
    out = np.empty((min(rows_max + 1, 1024), m, m))
    lo_k = np.empty(m)
    hi_k = np.empty(m)
    count = 0
    gap = False
    for s in range(max_steps):
        _a_times(deg, ptr, idx, v, w)   # w = W[s]
        if np.max(np.abs(w)) < tol:   # the first row under tol is the table's last
            if gap:   # the gap's row covers the steps up to s
                np.maximum(out[count - 1], np.abs(w), out[count - 1])
                return out[:count], s + 1, s + 1, np.zeros((m, m)), 0.0, 0
            if count == out.shape[0]:
                grown = np.empty((count + 1, m, m))
                grown[:count] = out[:count]
                out = grown
            out[count] = w
            return out[: count + 1], count + 1, count + 1, np.zeros((m, m)), 0.0, 0
        if tail_ok and count >= rows_max and s > m:   # stored rows as exact as the budget allows
            # W[s] = F W[s-1] with F >= 0: W[s] <= r W[s-1] gives W[s-1+t] <= r^t W[s-1]
            lo_k[:] = np.inf
            hi_k[:] = 0.0
            ok = True
            for i in range(m):   # row by row (the arrays' memory order)
                for k in range(m):
                    if prev[i, k] <= 0.0:
                        ok = False
                        break
                    r = w[i, k] / prev[i, k]
                    lo_k[k] = min(lo_k[k], r)
                    hi_k[k] = max(hi_k[k], r)
                if not ok:
                    break
            if ok:
                for k in range(m):
                    # the tail r^t overstates W by at most (r / rho)^t <= e^((hi - lo) t)
                    t_rel = min(span, 10.0 / (1.0 - hi_k[k])) if hi_k[k] < 1.0 else np.inf
                    if hi_k[k] >= 1.0 or (hi_k[k] - lo_k[k]) * t_rel > tight:
                        ok = False
                        break
            if ok:
                start = s - 1
                rate = min(np.max(hi_k) * (1.0 + 1e-12), np.nextafter(1.0, 0.0))
                top = np.max(prev)
                end = np.iinfo(np.int64).max
                if tol > 0.0 and top > tol:
                    end = start + int(np.ceil(np.log(tol / top) / np.log(rate))) + 1
                if not gap:
                    count = min(count, start)
                return out[:count], start, max(end, start), prev.copy(), rate, 2
        if count < rows_max:
            if count == out.shape[0]:
                grown = np.empty((min(2 * count, rows_max + 1), m, m))
                grown[:count] = out[:count]
                out = grown
            out[count] = w
            count += 1
        elif tail_ok:
            if not gap:   # the last stored row becomes the largest of the steps not stored
                gap = True
                if count == out.shape[0]:
                    grown = np.empty((count + 1, m, m))
                    grown[:count] = out[:count]
                    out = grown
                out[count] = np.abs(w)
                count += 1
            else:
                np.maximum(out[count - 1], np.abs(w), out[count - 1])
        else:
            return out[:count], count, count, np.zeros((m, m)), 0.0, 3
        prev[:] = w
        v -= dt_ko * w  # F_k v = v - dt k_o A_k v
    last = max_steps if gap else count   # a gap's row covers every step not stored
    return out[:count], last, last, np.zeros((m, m)), 0.0, 1


@njit(cache=True, nogil=True)
def _variance_sum(deg, ptr, idx, dt_ko, std, process, rtol, tight, tail_ok, min_saving,
                  max_steps):  # pragma: no cover - compiled
    """(S, done, steps, tails): see :func:`residual_variance`."""
    m = deg.shape[0]
    v = np.eye(m) * (dt_ko * std)
    w = np.empty((m, m))
    acc = np.eye(m) * std**2
    pw = (process / (dt_ko * std)) ** 2   # v[:, k] / (dt k_o std) = F_k^s e_k
    open_col = np.ones(m, dtype=np.bool_)
    lo = np.empty(m)
    hi = np.empty(m)
    c = np.empty(m)
    tails = 0
    for step in range(max_steps):
        _a_times(deg, ptr, idx, v, w)
        done = step >= m
        for i in range(m):   # row by row (the arrays' memory order)
            for k in range(m):
                if open_col[k]:
                    term = w[i, k] * w[i, k] + pw * v[i, k] * v[i, k]
                    acc[i, k] += term
                    if term > rtol * acc[i, k]:
                        done = False
        if done:
            return acc, True, step, tails
        if tail_ok and step > m:
            # x = F^s b >= 0 and |A x| <= c x, F x <= r x elementwise: every later term is
            # at most (c^2 + pw) x_i^2 r^(2t), a geometric series
            lo[:] = np.inf
            hi[:] = -np.inf
            c[:] = 0.0
            for i in range(m):
                for k in range(m):
                    if open_col[k]:
                        q = w[i, k] / v[i, k] if v[i, k] > 0.0 else np.nan
                        lo[k] = min(lo[k], q) if q == q else -np.inf
                        hi[k] = max(hi[k], q)
                        c[k] = max(c[k], abs(q))
            all_closed = True
            for k in range(m):
                if not open_col[k]:
                    continue
                if lo[k] > 0.0 and dt_ko * lo[k] <= 1.0 and hi[k] - lo[k] <= tight * lo[k]:
                    r = (1.0 - dt_ko * lo[k]) * (1.0 + 1e-12)
                    # a fast column is summed to rtol (exact), a slow one takes the tail
                    if r < 1.0 and -np.log(rtol) / (2.0 * (1.0 - r)) > min_saving:
                        f = r * r / (1.0 - r * r)
                        for i in range(m):
                            acc[i, k] += (c[k] * c[k] + pw) * v[i, k] * v[i, k] * f
                        open_col[k] = False
                        tails += 1
                        continue
                all_closed = False
            if all_closed:
                return acc, True, step, tails
        v -= dt_ko * w
    return acc, False, max_steps, tails


VARIANCE_TIGHTNESS = 1e-8   # ... and a variance's tail once (A x)_i / x_i agree to this
TAIL_MIN_SAVING = 20_000    # ... if summing on to rtol would take more steps than this
TABLE_BUDGET_BYTES = 64 * 2**20  # largest initial-response table a design stores per roster
MAX_RESPONSE_STEPS = 2_000_000   # steps of the error recursions before a design gives up


def initial_response(lap: np.ndarray, ko: float, dt: float, tol: float = 1e-8,
                     budget_bytes: int | None = None,
                     horizon: int | None = None, span: int = 100_000) -> Decay:
    """``W[s] = A_k F_k^s 1`` for every k as a :class:`~swarmftc.core.envelope.Decay`
    ``[s, i, k]``; dimensionless.

    With every observer starting from the same estimate, the initial error is
    ``z_k(0) = 1 e_k^T`` and its part of the residual at step ``s`` is ``W[s, i, k] e_k``.
    Rows are exact until ``max |W| < tol`` (``W[0] = I``; zero after), or until
    ``horizon`` steps if given (the rows a run can use). A table larger than
    ``budget_bytes`` (default :data:`TABLE_BUDGET_BYTES`) is not stored: when every ``F_k``
    is nonnegative (:func:`nonnegative_steps`), ``W[s+1] = F_k W[s] >= 0``, so ``W[s] <= r W[s-1]``
    elementwise gives ``W[s-1+t] <= r^t W[s-1]`` for every later t; the recursion runs on
    (without storing; the last stored row becomes the largest of the rows not stored)
    until the ratios ``W[s] / W[s-1]`` of every column agree so closely (the slowest
    mode has taken over) that over ``span`` steps, or ten time constants if fewer, the tail
    ``W[s-1] r^t`` (``r`` the largest ratio, at least the spectral radius) overstates ``W``
    by at most :data:`TAIL_TIGHTNESS` relative: an upper bound at every step, that close to
    exact over the steps a run reads. Otherwise a table over budget raises
    :class:`~swarmftc.errors.DesignError` naming the memory it would need.
    """
    m = lap.shape[0]
    budget_bytes = TABLE_BUDGET_BYTES if budget_bytes is None else budget_bytes
    rows_max = max(budget_bytes // (8 * m * m) - 1, 1)
    steps = MAX_RESPONSE_STEPS if horizon is None else max(int(horizon), 1)
    tail_ok = nonnegative_steps(lap, ko, dt)
    table, start, end, base, rate, status = _initial_envelope(
        *_csr(lap), dt * ko, tol, rows_max, steps, TAIL_TIGHTNESS, float(span), tail_ok,
        np.ones((m, m)))
    if status == 0 or (status == 1 and horizon is not None):
        return Decay.exact(table)
    if status == 2:
        decay = Decay(table, base, rate, start, end)
        return decay if horizon is None else decay.until(horizon)
    need = "more steps than a design runs" if status == 1 else (
        f"more than {budget_bytes / 2**20:.0f} MiB")
    raise DesignError(
        f"the observer's initial error decays too slowly for a threshold table of {m}x{m} "
        f"per step (it would need {need}), and with dt k_o (d_max + 1) = "
        f"{dt * ko * (np.max(np.diag(lap)) + 1):.3g} > 1 no geometric tail is certified: "
        f"use dt <= {gershgorin_dt(lap, ko):.4g} s, a better connected graph, or "
        "fdi.thresholds = 'constant'")


@njit(cache=True, nogil=True)
def _lossy_initial(deg, ptr, idx, loss, dt_ko, n_steps, pattern):  # pragma: no cover
    """One realisation of ``W[s]`` when in-link ``jj`` loses each message with probability
    ``loss[jj]`` (the observer then sums over the messages that arrived, as
    :func:`~swarmftc.core.observer.robot_step` does); link draws from ``pattern``."""
    m = deg.shape[0]
    v = np.ones((m, m))
    w = np.empty((m, m))
    out = np.empty((n_steps, m, m))
    for s in range(n_steps):
        for i in range(m):
            heard = 0.0
            for k in range(m):
                w[i, k] = 0.0
            for jj in range(ptr[i], ptr[i + 1]):
                j = idx[jj]
                if delivered(pattern, j, i, s, loss[jj]):
                    heard += 1.0
                    for k in range(m):
                        w[i, k] -= v[j, k]
            for k in range(m):
                w[i, k] += heard * v[i, k]
        for k in range(m):
            w[k, k] += v[k, k]
        out[s] = w
        v -= dt_ko * w
    return out


LOSSY_PATTERNS = 64     # loss realisations behind a lossy initial-error envelope
LOSSY_SIGMAS = 4.0      # envelope = |mean| + LOSSY_SIGMAS * std over the realisations


def lossy_initial_envelope(lap: np.ndarray, loss: np.ndarray, ko: float, dt: float,
                           nominal: Decay, patterns: int = LOSSY_PATTERNS,
                           sigmas: float = LOSSY_SIGMAS,
                           budget_bytes: int = TABLE_BUDGET_BYTES) -> Decay:
    """Envelope of ``|W[s]|`` (an exact :class:`~swarmftc.core.envelope.Decay`) when links
    lose messages; ``loss`` (m, m) is the loss probability of link j -> i as ``[i, j]``,
    ``nominal`` the loss-free term.

    Not a bound: lost messages make ``W`` random, and the envelope is the elementwise
    ``|mean| + sigmas * std`` over ``patterns`` seeded realisations, never below the
    loss-free ``|W|``. Losses slow the decay, so the table is ``1 / (1 - p_max)^2`` longer.
    It needs the loss-free table whole and its own within ``budget_bytes``, else
    :class:`~swarmftc.errors.DesignError` names the size.
    """
    deg, ptr, idx = _csr(lap)
    rows = np.repeat(np.arange(lap.shape[0]), np.diff(ptr))
    link_loss = np.ascontiguousarray(loss[rows, idx], dtype=np.float64)
    p_max = float(link_loss.max(initial=0.0))
    if p_max <= 0.0:
        return Decay.exact(np.abs(nominal.table)) if nominal.is_exact else nominal
    m = lap.shape[0]
    steps = int(np.ceil(nominal.end / (1.0 - p_max) ** 2))
    need = 2 * steps * 8 * m * m
    if not nominal.is_exact or need > budget_bytes:
        raise DesignError(
            f"lossy links with statistical thresholds need the initial-error table of a "
            f"{m}-robot team over {steps} steps, {need / 2**20:.0f} MiB (more than "
            f"{budget_bytes / 2**20:.0f} MiB): for a team this size use fdi.thresholds = "
            "'constant' or loss-free links")
    table = nominal.table
    total = np.zeros((steps, m, m))
    square = np.zeros_like(total)
    for r in range(patterns):
        w = _lossy_initial(deg, ptr, idx, link_loss, dt * ko, steps, (1 << 62) + r)
        total += w
        square += w * w
    mean = total / patterns
    std = np.sqrt(np.maximum(square / patterns - mean * mean, 0.0))
    env = np.abs(mean) + sigmas * std
    env[: len(table)] = np.maximum(env[: len(table)], np.abs(table))
    return Decay.exact(env)


def fault_response(initial: Decay, dt: float) -> np.ndarray:
    """``G[q, i, l]``: residual of observer i about l, q steps after a unit constant fault on l,
    from an exact initial-response table (:func:`detection_delay` streams it for any team).

    ``G[q] = dt * sum_{p<q} W[p]`` (m/s of fault -> m of residual); ``G[0] = 0`` and
    ``G -> 1/k_o`` (the steady signature ``phi / k_o``). Shape (S+1, m, m).
    """
    if not initial.is_exact:
        raise ValueError("fault_response needs an exact table")
    cum = np.cumsum(initial.table, axis=0) * dt
    return np.concatenate([np.zeros((1, *initial.shape)), cum])


@njit(cache=True, nogil=True)
def _lossy_variance(deg, ptr, idx, q, dt_ko, std, rtol, max_steps):  # pragma: no cover
    """Stationary ``S[i, k]`` and ``P_k`` (m, m, m) under i.i.d. message loss (see
    :func:`lossy_moments`); ``q`` (nnz,) is each in-link's delivery probability."""
    m = deg.shape[0]
    out = np.empty((m, m))
    moments = np.empty((m, m, m))
    mean_deg = np.zeros(m)
    for i in range(m):
        for e in range(ptr[i], ptr[i + 1]):
            mean_deg[i] += q[e]
    pm = np.empty((m, m))
    mp = np.empty((m, m))
    var = np.empty(m)
    c = dt_ko
    for k in range(m):
        p = np.zeros((m, m))
        converged = False
        for step in range(max_steps):
            for i in range(m):
                var[i] = _link_draw_term(ptr, idx, q, p, i)
            _mean_a_rows(mean_deg, ptr, idx, q, k, p, pm)       # F P = P - c A P
            for i in range(m):
                for j in range(m):
                    pm[i, j] = p[i, j] - c * pm[i, j]
            _mean_a_rows(mean_deg, ptr, idx, q, k, pm.T, mp.T)  # (FP) A^T = (A (FP)^T)^T
            change = 0.0
            size = 0.0
            for i in range(m):
                for j in range(m):
                    new = pm[i, j] - c * mp[i, j]
                    if i == j:
                        new += c * c * var[i]
                        if i == k:
                            new += c * c * std * std
                    change = max(change, abs(new - p[i, j]))
                    size = max(size, abs(new))
                    p[i, j] = new
            if not np.isfinite(size):
                break
            if step >= m and change <= rtol * size:
                converged = True
                break
        if not converged:
            return out, moments, False
        moments[k] = p
        _mean_a_rows(mean_deg, ptr, idx, q, k, p, pm)
        _mean_a_rows(mean_deg, ptr, idx, q, k, pm.T, mp.T)  # A P A^T
        for i in range(m):
            out[i, k] = (mp[i, i] + _link_draw_term(ptr, idx, q, p, i)
                         + (std * std if i == k else 0.0))
    return out, moments, True


@njit(cache=True, inline="always")
def _link_draw_term(ptr, idx, q, p, i):  # pragma: no cover - compiled
    """``sum_e q_e (1 - q_e) (P_ii + P_jj - 2 P_ij)`` over the in-links e = j -> i."""
    v = 0.0
    for e in range(ptr[i], ptr[i + 1]):
        j = idx[e]
        v += q[e] * (1.0 - q[e]) * (p[i, i] + p[j, j] - 2.0 * p[i, j])
    return v


@njit(cache=True)
def _mean_a_rows(mean_deg, ptr, idx, q, k, p, out):  # pragma: no cover - compiled
    """out = E[A_k] p, ``E[A_k] = E[L] + e_k e_k^T`` with in-link delivery probabilities q."""
    m = p.shape[0]
    for i in range(m):
        d = mean_deg[i] + (1.0 if i == k else 0.0)
        for j in range(m):
            out[i, j] = d * p[i, j]
        for e in range(ptr[i], ptr[i + 1]):
            for j in range(m):
                out[i, j] -= q[e] * p[idx[e], j]


def lossy_moments(lap: np.ndarray, loss: np.ndarray, ko: float, dt: float, std: float,
                  rtol: float = 1e-12,
                  max_steps: int = 5_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Stationary second moments when link j -> i loses each message independently with
    probability ``loss[i, j]`` ((m, m), as :func:`lossy_initial_envelope`; the receiver sums
    eq. 14 over what arrived): per-axis residual variance ``S[i, k]`` (m^2) and the error
    covariance ``P[k] = E[z_k z_k^T]`` (m, m, m), m^2.

    ``A_k(s) = E[A_k] + sum_e (delta_e - q_e) G_e`` with ``G_e = e_i (e_i - e_j)^T`` for
    link e = j -> i, delivered (``delta_e = 1``) with probability ``q_e``, independently of
    ``z_k(s)``. So ``P <- F P F^T + (dt k_o)^2 (sum_e q_e (1 - q_e) (P_ii + P_jj - 2 P_ij)
    e_i e_i^T + std^2 e_k e_k^T)`` exactly, with ``F = I - dt k_o E[A_k]``, and
    ``S_k = diag(E[A_k] P E[A_k]^T) + (the same link term) + std^2 e_k``. Equal to
    :func:`residual_variance` without loss, and to Monte Carlo with it (tested). Losses
    *lower* most of ``S`` (fewer terms in each residual); what they add is spread: ``r`` is
    a mixture over the messages heard (:func:`~swarmftc.core.thresholds.lossy_steady`).
    """
    deg, ptr, idx = _csr(lap)
    rows = np.repeat(np.arange(lap.shape[0]), np.diff(ptr))
    q = np.ascontiguousarray(1.0 - loss[rows, idx], dtype=np.float64)
    out, moments, ok = _lossy_variance(deg, ptr, idx, q, dt * ko, std, rtol, max_steps)
    if not ok:
        raise RuntimeError("observer error does not decay under these losses")
    return out, moments


def residual_variance(lap: np.ndarray, ko: float, dt: float, std: float, rtol: float = 1e-12,
                      max_steps: int = 5_000_000, process: float = 0.0,
                      tail_after: int = TAIL_MIN_SAVING) -> np.ndarray:
    """Stationary per-axis variance ``S[i, k]`` (m^2) of ``r[i, k]`` under white noise ``std``.

    Sum of the discrete Lyapunov series ``P_k = sum_s F_k^s b_k b_k^T F_k^sT`` with
    ``b_k = dt k_o std e_k``, then ``S_k = A_k P_k A_k^T + std^2 e_k e_k^T`` (diagonal only),
    for all k at once in O(m nnz) per step. Equal to ``scipy.linalg.solve_discrete_lyapunov``
    per k (tested).

    ``process`` (m per step, per axis): white model error, ``y_k`` moving by that much each
    period where the observers assume it still (a plant that does not give ``x' = u``
    exactly). It enters every observer's error about k alike, ``z_k += 1 e``, and since
    ``A_k 1 = e_k`` adds ``process^2 sum_s (F_k^s e_k)_i^2`` to ``S[i, k]``.

    The series is summed until its terms fall below ``rtol`` of the sum, or, when every
    ``F_k`` is nonnegative (:func:`nonnegative_steps`), until a column's slowest mode has
    taken over: ``x = F_k^s e_k >= 0`` with ``F_k x <= r x`` and ``|A_k x| <= c x``
    elementwise bounds every later term by ``(c^2 + w) x_i^2 r^(2t)``, and the geometric
    rest is added in closed form once the ratios ``(A_k x)_i / x_i`` agree to
    :data:`VARIANCE_TIGHTNESS` (an upper bound, within about twice that of exact), for a
    column whose sum to ``rtol`` would take over ``tail_after`` more steps. That
    makes the cost ``O(m nnz)`` per step for the few hundred steps the fast modes take to
    die down, not the thousands of time constants of a large team's slowest mode.
    """
    acc, ok, _, _ = _variance_sum(*_csr(lap), dt * ko, std, process, rtol, VARIANCE_TIGHTNESS,
                                  nonnegative_steps(lap, ko, dt), float(tail_after), max_steps)
    if not ok:
        raise RuntimeError("observer error does not decay: the graph or dt is not stable")
    return acc


def _stationary(f: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``P = F P F^T + Q`` (m, m) for a stable ``F``."""
    from scipy.linalg import solve_discrete_lyapunov

    return solve_discrete_lyapunov(f, q)


def transition_excess(lap_old: np.ndarray, lap_new: np.ndarray, keep: np.ndarray, ko: float,
                      dt: float, std: float, process: float = 0.0, rtol: float = 1e-3,
                      max_steps: int = 1_000_000) -> tuple[np.ndarray, int]:
    """What the residuals' variance carries over when every observer switches at one step
    from the roster of ``lap_old`` (m_o, m_o) to the one of ``lap_new`` (m_n, m_n), the
    robots at positions ``keep`` (m_n,) of the old roster (:mod:`~swarmftc.core.agreement`).

    At the switch each error ``z_k`` has the old roster's stationary covariance, restricted
    to the observers kept: ``P_0 = P_old[keep, keep]``; then ``P_{t+1} = F P_t F^T + Q`` under
    the new roster, so ``P_t = P + F^t (P_0 - P) F^tT`` with ``P`` its stationary covariance,
    and the per-axis variance of ``r[i, k]`` at ``t`` steps after the switch is the new
    roster's stationary one plus ``E_t[i, k] = (A_k F^t (P_0 - P) F^tT A_k^T)_ii``. Returns
    the largest ``E_t`` over ``t`` (m_n, m_n) m^2, [observer, robot] (at least 0) and the
    number of steps after which ``E_t`` stays below ``rtol`` times the new stationary
    variance (certified, not the first step under it). ``O(m nnz)`` per component and step
    (:func:`_excess_scan`, compiled, without the GIL), from dense stationary covariances:
    for rosters of tens of robots."""
    m_n = lap_new.shape[0]
    dtko = dt * ko
    excess = np.zeros((m_n, m_n))
    steps = 0
    steady = residual_variance(lap_new, ko, dt, std, process=process)
    def model(lap: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``A_k``, ``F_k`` and the noise covariance ``Q_k`` of the ``z_k`` recursion."""
        a = a_matrix(lap, k)
        q = np.full(a.shape, process ** 2)
        q[k, k] += (dtko * std) ** 2
        return a, np.eye(len(a)) - dtko * a, q

    csr = _csr(lap_new)
    for k in range(m_n):
        _, f_old, q_old = model(lap_old, int(keep[k]))
        a_new, f_new, q_new = model(lap_new, k)
        d = _stationary(f_old, q_old)[np.ix_(keep, keep)] - _stationary(f_new, q_new)
        limit = rtol * steady[:, k]
        # a certificate that E stays under the limit (_excess_scan): F Y F^T = Y - I <= Y
        y = _stationary(f_new, np.eye(m_n))
        whiten = np.linalg.inv(np.linalg.cholesky(y))
        reach = float(np.max(np.einsum("ij,jl,il->i", a_new, y, a_new)
                             / np.maximum(limit, np.finfo(float).tiny)))
        col = np.zeros(m_n)
        t = _excess_scan(*csr, k, dtko, np.ascontiguousarray(d), limit, col, whiten, reach,
                         max_steps)
        if t < 0:
            raise RuntimeError("the switched observer error does not settle")
        excess[:, k] = col
        steps = max(steps, t)
    return excess, steps


CERTIFY_EVERY = 32  # steps between the scan's checks that the excess stays under its limit


@njit(cache=True, nogil=True)
def _excess_scan(deg, ptr, idx, k, dt_ko, d, limit, excess, whiten, reach,
                 max_steps):  # pragma: no cover - compiled
    """The scan of :func:`transition_excess` for robot ``k``: from ``d = P_0 - P`` (m, m),
    ``E_t = diag(A_k d A_k^T)``, ``excess = max(excess, E_t)`` (m,) and ``d <- F_k d
    F_k^T`` each step, through the graph (``deg``, ``ptr``, ``idx``: :class:`LapCSR`;
    ``O(m nnz)`` a step: ``F d F^T = d - dt k_o (A d + (A d)^T) + (dt k_o)^2 A d A^T``),
    without the GIL (a realtime robot's planner runs it beside the loop). Returns the
    step after the last at which some ``|E_t[i]| > limit[i]``, or -1 if not certified
    within ``max_steps``; ``d`` is overwritten, ``excess`` updated in place.

    A residual's excess can pass under its limit and rise again (it is a sum of modes of
    both signs), so the scan goes on until no later step can exceed it: with ``Y = F Y F^T
    + I`` (``whiten = chol(Y)^-1``), ``|d| <= c Y`` for ``c = ||whiten d whiten^T||_F``
    (Loewner order), and then every later ``d`` too (``F Y F^T <= Y``), so ``|E[i]| <= c
    a_i^T Y a_i``: certified once ``c * reach <= 1`` (``reach = max_i a_i^T Y a_i /
    limit[i]``), checked every :data:`CERTIFY_EVERY` steps."""
    m = d.shape[0]
    cols = np.full(m, k, dtype=np.int64)
    ad = np.empty((m, m))
    adt = np.empty((m, m))
    ada = np.empty((m, m))
    wd = np.empty((m, m))
    last = -1   # the last step at which some E is over its limit
    for t in range(max_steps):
        _a_times_cols(deg, ptr, idx, cols, d, ad)        # A d
        for i in range(m):
            for j in range(m):
                adt[i, j] = ad[j, i]                      # (A d)^T = d A^T
        _a_times_cols(deg, ptr, idx, cols, adt, ada)     # A d A^T
        for i in range(m):
            e = ada[i, i]
            if e > excess[i]:
                excess[i] = e
            if abs(e) > limit[i]:
                last = t
        if last < t and t % CERTIFY_EVERY == 0:   # |d| <= c Y from here on?
            for i in range(m):                     # wd = whiten d (whiten lower triangular)
                for j in range(m):
                    acc = 0.0
                    for l in range(i + 1):
                        acc += whiten[i, l] * d[l, j]
                    wd[i, j] = acc
            c2 = 0.0
            for i in range(m):                     # ||wd whiten^T||_F^2
                for j in range(m):
                    acc = 0.0
                    for l in range(j + 1):
                        acc += wd[i, l] * whiten[j, l]
                    c2 += acc * acc
            if c2 * reach * reach <= 1.0:
                return last + 1
        for i in range(m):
            for j in range(i, m):
                v = (d[i, j] - dt_ko * (ad[i, j] + ad[j, i])
                     + dt_ko * dt_ko * 0.5 * (ada[i, j] + ada[j, i]))
                d[i, j] = v
                d[j, i] = v
    return -1


@njit(cache=True, nogil=True)
def _advance_ones(lap, dt_ko, v, steps):  # pragma: no cover - compiled
    """``v <- F_k^steps v`` for every k (column k of ``v``, (m, m)), in place; ``lap``:
    :class:`LapCSR`. From ``v = 1``: ``F_k^steps 1``."""
    w = np.empty_like(v)
    for _ in range(steps):
        _a_times(lap.deg, lap.ptr, lap.idx, v, w)
        v -= dt_ko * w


class OnesPowers:
    """``F_k^t 1`` for every k (column k, (m, m)) at any step ``t`` of one roster's
    observer recursion (``dt_ko``: ``dt k_o``), bit for bit what ``t`` steps from ``1``
    give, continued from the latest checkpoint at or before ``t``: earlier calls leave one
    every :attr:`EVERY` steps (at most ``budget`` bytes of them). A batch whose trials
    switch rosters at different steps then iterates at most ``EVERY`` steps per switch
    after the first, not ``t`` (the paper's team: 1.6 ms at step 5,000). Thread-safe."""

    EVERY = 256

    def __init__(self, lap: np.ndarray, dt_ko: float, budget: int = TABLE_BUDGET_BYTES):
        m = lap.shape[0]
        self._lap, self._dt_ko = LapCSR(*_csr(lap)), float(dt_ko)
        self._room = budget // (8 * m * m)   # checkpoints kept besides step 0
        self._saved = {0: np.ones((m, m))}   # step -> F_k^step 1 (never written after)
        self._lock = threading.Lock()

    def at(self, step: int) -> np.ndarray:
        """``F_k^step 1`` (m, m), a new array."""
        step = int(step)
        with self._lock:
            start = max(t for t in self._saved if t <= step)
            v = self._saved[start].copy()
        while start < step:
            stop = min((start // self.EVERY + 1) * self.EVERY, step)
            _advance_ones(self._lap, self._dt_ko, v, stop - start)
            start = stop
            if start % self.EVERY == 0:
                with self._lock:
                    if start not in self._saved and len(self._saved) <= self._room:
                        self._saved[start] = v.copy()
        return v


def switched_initial_response(lap_old: np.ndarray, lap_new: np.ndarray, keep: np.ndarray,
                              ko: float, dt: float, step: int, tol: float = 1e-8,
                              max_steps: int = MAX_RESPONSE_STEPS,
                              powers: OnesPowers | None = None) -> Decay:
    """The initial error's part of the residuals after a switch at ``step`` (as
    :func:`transition_excess`), per unit of initial error: ``A_new F_new^t u`` over the
    steps ``t`` after it, ``u = (F_old^step 1)[keep]`` the old roster's initial error then,
    as a :class:`~swarmftc.core.envelope.Decay` [t, observer, robot] (m_n, m_n), exact
    where stored, its largest rows where not, then a certified geometric tail (every ``F``
    nonnegative: :func:`initial_response`), or exact rows to ``tol`` otherwise.
    ``powers``: the old roster's :class:`OnesPowers`, whose checkpoints later switches
    reuse (a new one if None).

    The new roster's own term (:func:`initial_response` read at ``step + t``) is the same
    quantity only for ``u = F_new^step 1``; where the old roster's slow mode has left a
    different shape (a large team, whose initial error takes minutes to die down), the
    residuals of the observers that heard a removed robot jump at the switch by what it
    held of their sum (``A_new u`` against ``A_old`` of the same state): this is that jump
    and its decay."""
    keep = np.asarray(keep, dtype=np.int64)
    if powers is None:
        powers = OnesPowers(lap_old, dt * ko)
    u = powers.at(step)
    u = np.ascontiguousarray(np.maximum(u[np.ix_(keep, keep)], 0.0))
    m = lap_new.shape[0]
    tail_ok = nonnegative_steps(lap_new, ko, dt)
    rows_max = 1 if tail_ok else max(TABLE_BUDGET_BYTES // (8 * m * m) - 1, 1)
    table, start, end, base, rate, status = _initial_envelope(
        *_csr(lap_new), dt * ko, tol, rows_max, max_steps, TAIL_TIGHTNESS, float(max_steps),
        tail_ok, u)
    if status in (0, 2):   # rows may be signed: the caller reads |d|
        return Decay(table, base if status == 2 else np.zeros((m, m)), rate, start, end)
    raise DesignError(f"the initial error after a switch of a {m}-robot team does not die "
                      f"down in {max_steps} steps with dt k_o (d_max + 1) = "
                      f"{dt * ko * (np.max(np.diag(lap_new)) + 1):.3g} > 1")


def warm_switch_kernels() -> None:
    """Compile (or load from numba's cache) every kernel a roster switch runs
    (:func:`switched_initial_response`, :func:`transition_excess`,
    :func:`switch_excess_bound`), on a 3-robot complete
    graph losing one robot: milliseconds once cached, about 8 s on a fresh install. A
    robot process does it before its first period, where a compile in the loop stalls it
    for seconds at its first resize (its teammates then excluded it as silent)."""
    full = 3.0 * np.eye(3) - np.ones((3, 3))
    pair = 2.0 * np.eye(2) - np.ones((2, 2))
    keep = np.arange(2)
    switched_initial_response(full, pair, keep, 1.0, 0.01, 1)
    transition_excess(full, pair, keep, 1.0, 0.01, 0.01)
    switch_excess_bound(full, pair, keep, 1.0, 0.01, 0.01, np.ones((2, 2)))


SWITCH_TIGHTNESS = 1e-8   # a switch bound's geometric tail once the ratios agree to this


def switch_excess_bound(lap_old: np.ndarray, lap_new: np.ndarray, keep: np.ndarray,
                        ko: float, dt: float, std: float, steady: np.ndarray,
                        process: float = 0.0, rtol: float = 1e-3,
                        max_steps: int = MAX_RESPONSE_STEPS
                        ) -> tuple[np.ndarray, int, np.ndarray]:
    """An upper bound on what a switch carries over (as :func:`transition_excess`) for any
    team size, in ``O(steps nnz m)`` per changed observer: the largest variance
    ``(m_n, m_n)`` m^2 each residual ``r[i, k]`` can have after the switch; the steps
    after which the standard deviation stays within the third result
    ``(m_n, m_n)`` (m) of the new stationary ``sqrt(steady)`` ((m_n, m_n) m^2).

    The kept part ``y = z_old[keep]`` of the old roster's error obeys the new recursion
    driven by one more input: ``y(s+1) = F_new y(s) + w(s) + d(s)`` with
    ``d_j = -dt k_o sum_{l in N_j removed} (z_j - z_l)``, nonzero only at the observers
    ``J`` that heard a removed robot. So ``t`` steps after the switch the residual is the
    new roster's stationary process plus ``sum_s A F^(t+s) d(-1-s)``, Gaussian, whose
    standard deviation is at most ``b_t[i] = sum_j sigma_j sum_(q >= t) |A F^q e_j|_i``
    (Minkowski), ``sigma_j`` the old roster's stationary deviation of ``d_j``; whatever
    its correlation with the rest, ``Var r <= (sqrt(steady) + b_t)^2``. ``sigma`` comes
    from the old roster's impulse responses (:func:`_difference_variance`), ``b_t`` from
    the new one's (:func:`_switch_response`): with every ``F`` nonnegative
    (:func:`nonnegative_steps`) each sum ends in closed form (a telescoped sum once
    ``A F^q e_j >= 0``, whose value then also bounds every later ``b_t``, or, where the
    terms become negligible first, ``2 max_i Y_s[i] A^-1 1 / (dt k_o)^2`` for the rest:
    :func:`_rest_factors`; a certified geometric tail for ``sigma``, or its rest bounded
    where its terms become negligible first: :func:`_difference_rest`). Where some ``F`` has
    negative entries, the sums stop once their terms are negligible (under 1e-12 of the
    tolerance, and of the sum for ``sigma``), not certified. Lossless links only.
    """
    m_o, m_n = lap_old.shape[0], lap_new.shape[0]
    keep = np.asarray(keep, dtype=np.int64)
    new_of = np.full(m_o, -1, dtype=np.int64)
    new_of[keep] = np.arange(m_n)
    changed = changed_rows(lap_old, keep)
    if not len(changed.rows):
        return steady.copy(), 0, np.zeros((m_n, m_n))
    dt_ko = dt * ko
    sig2, top, ok = _difference_variance(LapCSR(*_csr(lap_old)), changed, dt_ko, std,
                                         process, 1e-12, SWITCH_TIGHTNESS,
                                         nonnegative_steps(lap_old, ko, dt), max_steps)
    if not ok:
        raise RuntimeError("observer error does not decay: the graph or dt is not stable")
    sig2 += _difference_rest(lap_old, changed, top, dt_ko, (process / std) ** 2)
    sigma = dt_ko * np.sqrt(np.maximum(sig2[:, keep], 0.0))    # (p, m_n) per axis
    floor = (np.sqrt(1.0 + rtol) - 1.0) * np.sqrt(steady)
    bump, closed, rest, tail, ok = _switch_response(
        LapCSR(*_csr(lap_new)), new_of[changed.rows], np.ascontiguousarray(sigma), dt_ko,
        floor, nonnegative_steps(lap_new, ko, dt), max_steps)
    if not ok:
        raise RuntimeError("the switched observer error does not settle")
    cols = np.flatnonzero(tail > 0.0)   # closed on negligible terms: bound the rest
    if len(cols):
        extra = tail[cols] * _rest_factors(lap_new, cols, dt_ko)
        bump[:, cols] += extra
        rest[:, cols] = extra
    return (np.sqrt(steady) + bump) ** 2, int(closed.max()), rest


def _rest_factors(lap: np.ndarray, cols: np.ndarray, dt_ko: float) -> np.ndarray:
    """``2 A_k^-1 1 / (dt k_o)^2`` (m, len(cols)) for each k in ``cols``: with ``F_k = I -
    dt k_o A_k`` nonnegative, a bound on ``sum_(q >= s) |A_k F_k^q e_j|`` per unit of ``max
    Y_s`` (``Y_s = F_k^s e_j >= 0``), since ``|A Y_q| <= (Y_q + Y_(q+1)) / (dt k_o)``, and
    ``A^-1 >= 0`` gives ``sum_(q >= s) Y_q = (I - F)^-1 Y_s <= max Y_s A^-1 1 / (dt k_o)``
    (a sparse solve per column)."""
    factor = _sparse_a_factor(lap)
    out = np.empty((lap.shape[0], len(cols)))
    for c, k in enumerate(cols):
        out[:, c] = factor(k).solve(np.ones(lap.shape[0]))
    return 2.0 * np.maximum(out, 0.0) / dt_ko ** 2


def _sparse_a_factor(lap: np.ndarray):
    """A function ``k -> splu(A_k)`` (sparse LU of ``A_k = lap + e_k e_k^T``, m x m), for
    the solves of the rests above 20 robots (:func:`_rest_factors`,
    :func:`_difference_rest`)."""
    from scipy.sparse import csc_matrix
    from scipy.sparse.linalg import splu

    m = lap.shape[0]
    base = csc_matrix(lap)
    return lambda k: splu((base + csc_matrix(([1.0], ([k], [k])), shape=(m, m))).tocsc())


def _difference_rest(lap: np.ndarray, changed: ChangedRows, top: np.ndarray, dt_ko: float,
                     pw: float) -> np.ndarray:
    """What :func:`_difference_variance` left out (p, m) m^2 where a column stopped on
    negligible terms with ``F_k`` nonnegative (``top[k] = max v_s > 0``: the state it
    stopped at; 0 elsewhere). With ``v_q >= 0`` and ``sum_q c . v_q = 0`` (``A_k 1 =
    e_k``, ``c . 1 = 0``): ``sum_(q >= s) (c . v_q)^2 <= (|c| . (I - F)^-1 v_s)^2`` and
    ``|run_q| <= |c| . (I - F)^-1 v_q``, so ``sum_(q >= s) run_q^2 <= (|c| . (I - F)^-2
    v_s)^2``; ``(I - F)^-1 = A^-1 / (dt k_o)`` is nonnegative, and ``v_s <= top 1``."""
    m, p = lap.shape[0], len(changed.rows)
    out = np.zeros((p, m))
    factor = _sparse_a_factor(lap)
    for k in np.flatnonzero(top > 0.0):
        lu = factor(k)
        u1 = np.maximum(lu.solve(np.ones(m)), 0.0) / dt_ko       # (I - F)^-1 1
        u2 = np.maximum(lu.solve(u1), 0.0) / dt_ko               # (I - F)^-2 1
        for jj in range(p):
            heard = changed.idx[changed.ptr[jj]:changed.ptr[jj + 1]]
            j, n = changed.rows[jj], len(heard)
            c1 = n * u1[j] + u1[heard].sum()
            c2 = n * u2[j] + u2[heard].sum()
            out[jj, k] = top[k] ** 2 * (c1 * c1 + pw * c2 * c2)
    return out


class ChangedRows(NamedTuple):
    """The observers of a switch whose in-neighbours lose robots, in old positions:
    ``rows`` (p,) and, in CSR (ptr (p + 1,), idx), the removed robots each one heard."""

    rows: np.ndarray
    ptr: np.ndarray
    idx: np.ndarray


def changed_rows(lap_old: np.ndarray, keep: np.ndarray) -> ChangedRows:
    """The :class:`ChangedRows` of a switch from the roster of ``lap_old`` (m_o, m_o) to
    the robots at positions ``keep`` (p = 0 if no kept robot heard a removed one)."""
    gone = np.setdiff1d(np.arange(lap_old.shape[0]), keep)
    rows, ptr, idx = [], [0], []
    for j in keep:
        heard = [int(l) for l in gone if lap_old[j, l] != 0.0]
        if heard:
            rows.append(int(j))
            idx.extend(heard)
            ptr.append(len(idx))
    return ChangedRows(np.array(rows, dtype=np.int64), np.array(ptr, dtype=np.int64),
                       np.array(idx, dtype=np.int64))


@njit(cache=True, inline="always")
def _geometric_squares(a, b, rho):  # pragma: no cover - compiled
    """``sum_(t >= 0) rho^t (a + b t)^2`` for 0 <= rho < 1."""
    one = 1.0 - rho
    return a * a / one + 2.0 * a * b * rho / one**2 + b * b * rho * (1.0 + rho) / one**3


@njit(cache=True, nogil=True)
def _difference_variance(lap, changed, dt_ko, std, process, rtol, tight, tail_ok,
                         max_steps):  # pragma: no cover - compiled
    """``Var(c_j . z_k)`` (p, m) m^2 per axis in the roster of ``lap`` (stationary), for
    ``c_j = sum_(l in heard) (e_j - e_l)`` of each changed row (:class:`ChangedRows`) and
    every robot k, but for the rest of a column that stopped on negligible terms with
    ``tail_ok``: the state's largest entry there (m,) (0 elsewhere), from which
    :func:`_difference_rest` bounds it; and whether every column was summed.

    ``z_k = sum_s F_k^s (b w + process 1 e)``, ``v_s = F_k^s b`` with ``b = dt k_o std e_k``;
    the common part ``F_k^s 1 = 1 - sum_(q<s) v_q / std`` (``A_k 1 = e_k``) has
    ``c . F^s 1 = -sum_(q<s) c . v_q / std`` since ``c . 1 = 0``. Once ``F_k`` is nonnegative
    and the ratios ``v_(s+1) / v_s`` of a column lie in ``[lo, hi]`` within ``tight``,
    ``|c . v_(s+t)| <= hi^t (|c . v_s| + t (1 - lo / hi) |c| . v_s / 2)`` for every later t
    and both rests are summed in closed form (an upper bound)."""
    deg, ptr, idx = lap.deg, lap.ptr, lap.idx
    m = deg.shape[0]
    p = changed.rows.shape[0]
    v = np.eye(m) * (dt_ko * std)
    w = np.empty((m, m))
    acc = np.zeros((p, m))      # sum of (c . v_s)^2 + process^2 (c . F^s 1)^2
    run = np.zeros((p, m))      # sum_(q < s) c . v_q
    cv = np.empty(p)
    cabs = np.empty(p)
    open_col = np.ones(m, dtype=np.bool_)
    top = np.zeros(m)
    left = m
    pw = (process / std) ** 2
    for step in range(max_steps):
        _a_times(deg, ptr, idx, v, w)
        for k in range(m):
            if not open_col[k]:
                continue
            small = step >= m
            for jj in range(p):
                j = changed.rows[jj]
                n = changed.ptr[jj + 1] - changed.ptr[jj]
                c = n * v[j, k]
                a = n * abs(v[j, k])
                for e in range(changed.ptr[jj], changed.ptr[jj + 1]):
                    c -= v[changed.idx[e], k]
                    a += abs(v[changed.idx[e], k])
                cv[jj], cabs[jj] = c, a
                # every later term is below this once v has died down (no sign changes)
                if a * a + pw * run[jj, k] ** 2 > rtol * acc[jj, k]:
                    small = False
            if small:
                if tail_ok:   # the rest from v_s: _difference_rest
                    for i in range(m):
                        top[k] = max(top[k], v[i, k])
                open_col[k] = False
                left -= 1
                continue
            if tail_ok and step > 0:
                lo, hi = np.inf, -np.inf
                for i in range(m):
                    if v[i, k] <= 0.0:
                        lo = -np.inf
                        break
                    q = w[i, k] / v[i, k]
                    lo, hi = min(lo, q), max(hi, q)
                if lo > 0.0 and dt_ko * hi < 1.0 and hi - lo <= tight * lo:
                    r_hi = min((1.0 - dt_ko * lo) * (1.0 + 1e-12), np.nextafter(1.0, 0.0))
                    r_lo = 1.0 - dt_ko * hi
                    slope = 0.5 * (1.0 - r_lo / r_hi)
                    for jj in range(p):
                        a, b = abs(cv[jj]), slope * cabs[jj]
                        acc[jj, k] += _geometric_squares(a, b, r_hi * r_hi)
                        if pw > 0.0:   # |c . F^(s+t) 1| <= sum_(q >= s+t) |c . v_q| / std
                            one = 1.0 - r_hi
                            a2 = a / one + b * r_hi / one**2
                            acc[jj, k] += pw * _geometric_squares(a2, b / one, r_hi * r_hi)
                    open_col[k] = False
                    left -= 1
                    continue
            for jj in range(p):
                acc[jj, k] += cv[jj] * cv[jj] + pw * run[jj, k] ** 2
                run[jj, k] += cv[jj]
        if left == 0:
            return acc, top, True
        v -= dt_ko * w
    return acc, top, False


@njit(cache=True, nogil=True)
def _switch_response(lap, rows, sigma, dt_ko, floor, tail_ok, max_steps):  # pragma: no cover
    """``b_0[i, k] = sum_j sigma[j, k] sum_q |A_k F_k^q e_j|_i`` (m, m) over the changed
    rows j (p,) of the new roster; per column the step ``s`` its sums closed (m,) and the
    bound ``b_s`` (m, m) on every later ``b_t``; per column, where it closed on negligible
    terms with ``F`` nonnegative, ``sum_j sigma_j max_i Y_s[i]`` (m,) (else 0), whose rest
    :func:`switch_excess_bound` then bounds; whether every column closed.
    ``Y = F_k^q e_j`` for every k at once; once ``A Y >= 0`` in a column (then for every
    later q, ``F`` being nonnegative), the rest telescopes:
    ``sum_(q >= s) A F^q e_j = Y_s / (dt k_o)``, so ``b_t <= b_s = sum_j sigma_j Y_s /
    (dt k_o)`` for t >= s. Otherwise a column closes once every term is under 1e-12 of
    ``floor`` (m, m), with ``b_s = 0``: with ``F`` nonnegative its rest is bounded after
    (the third result); with negative entries it is not certified."""
    deg, ptr, idx = lap.deg, lap.ptr, lap.idx
    m = deg.shape[0]
    p = rows.shape[0]
    y = np.zeros((p, m, m))
    for jj in range(p):
        y[jj, rows[jj], :] = 1.0
    w = np.empty((p, m, m))
    bump = np.zeros((m, m))
    rest = np.zeros((m, m))
    tail = np.zeros(m)
    closed = np.full(m, -1, dtype=np.int64)
    left = m
    for step in range(max_steps):
        for jj in range(p):
            _a_times(deg, ptr, idx, y[jj], w[jj])
        for k in range(m):
            if closed[k] >= 0:
                continue
            done = True      # A Y >= 0 everywhere in the column (certificate) ...
            tiny = True      # ... or every term negligible
            for jj in range(p):
                for i in range(m):
                    if w[jj, i, k] < 0.0:
                        done = False
                    if sigma[jj, k] * abs(w[jj, i, k]) > 1e-12 * floor[i, k]:
                        tiny = False
            if tail_ok and done and step > 0:   # b_t <= b_s from here on
                for i in range(m):
                    r = 0.0
                    for jj in range(p):
                        r += sigma[jj, k] * y[jj, i, k] / dt_ko
                    bump[i, k] += r
                    rest[i, k] = r
                closed[k] = step
                left -= 1
                continue
            if tiny and step > m:
                if tail_ok:   # the rest from Y_s: switch_excess_bound
                    for jj in range(p):
                        top = 0.0
                        for i in range(m):
                            top = max(top, y[jj, i, k])
                        tail[k] += sigma[jj, k] * top
                closed[k] = step
                left -= 1
                continue
            for jj in range(p):
                s = sigma[jj, k]
                for i in range(m):
                    bump[i, k] += s * abs(w[jj, i, k])
        if left == 0:
            return bump, closed, rest, tail, True
        for jj in range(p):
            y[jj] -= dt_ko * w[jj]
    return bump, closed, rest, tail, False


FINISH_AFTER = 1000          # steps a delay bound streams before it may solve the rest
FINISH_TIGHTNESS = 1e-5     # ... once the ratios v[s] / v[s-1] agree to this (of 1 - r)


@njit(cache=True, nogil=True)
def _fault_crossing(lap, cols, dt_ko, ko, size, steady, term, t0, max_steps, never,
                    finish):  # pragma: no cover - compiled
    """First ``q`` with ``|G[q, i, l]| size > 2 mu[i, l](t0 + q)`` for the robots ``l`` in
    ``cols`` (see :func:`detection_delay`), ``G[q] = (1 - F_l^q 1) / k_o``; (m, len(cols)),
    inf where none by ``max_steps`` or where ``never`` (m, len(cols)) says it cannot be.
    With ``finish`` (every F_l nonnegative), pairs still open after :data:`FINISH_AFTER`
    steps in the thresholds' geometric tail are solved in closed form once each column's
    slowest mode has taken over (``v[q + t] <= r^t v[q]``): an upper bound on their step.
    lap: :class:`LapCSR`; term: :class:`~swarmftc.core.envelope.Term` of the thresholds'
    decaying part."""
    deg, ptr, idx = lap.deg, lap.ptr, lap.idx
    table, base, rate, start, end = term.table, term.base, term.rate, term.start, term.end
    m = deg.shape[0]
    nc = cols.shape[0]
    v = np.ones((m, nc))
    w = np.empty((m, nc))
    prev = np.ones((m, nc))
    out = np.full((m, nc), np.inf)
    left = 0
    for i in range(m):
        for c in range(nc):
            if not never[i, c]:
                left += 1
    for q in range(max_steps):
        s = t0 + q
        f = tail_factor(rate, start, end, s)
        for i in range(m):
            for c in range(nc):
                if out[i, c] != np.inf or never[i, c]:
                    continue
                k = cols[c]
                mu = steady[i, k] + decay_at(table, base, start, f, s, i, k)
                if abs(1.0 - v[i, c]) / ko * size > 2.0 * mu:
                    out[i, c] = q
                    left -= 1
        if left == 0:
            break
        if finish and q >= FINISH_AFTER and s >= start and q % 16 == 0:
            if _finish(cols, ko, size, steady, term, t0, q, max_steps, never, v, prev, out):
                break
        prev[:] = v
        _a_times_cols(deg, ptr, idx, cols, v, w)
        v -= dt_ko * w
    return out


@njit(cache=True)
def _finish(cols, ko, size, steady, term, t0, q, max_steps, never, v, prev,
            out):  # pragma: no cover - compiled
    """Solve every open pair of :func:`_fault_crossing` in closed form if each column's
    ratios ``v[q] / v[q-1]`` agree to :data:`FINISH_TIGHTNESS`; True if it did."""
    base, rate, start, end = term.base, term.rate, term.start, term.end
    m, nc = v.shape
    r = np.empty(nc)
    for c in range(nc):
        lo = np.inf
        hi = 0.0
        for i in range(m):
            if prev[i, c] <= 0.0 or v[i, c] <= 0.0:
                return False
            x = v[i, c] / prev[i, c]
            lo = min(lo, x)
            hi = max(hi, x)
        if hi >= 1.0 or hi - lo > FINISH_TIGHTNESS * (1.0 - hi):
            return False
        r[c] = min(hi * (1.0 + 1e-12), np.nextafter(1.0, 0.0))
    for i in range(m):
        for c in range(nc):
            if out[i, c] != np.inf or never[i, c]:
                continue
            k = cols[c]
            # smallest t with (1 - r^t v) size / k_o > 2 (steady + base rate^(s - start)):
            # the left side grows and the right side falls with t, so bisect
            lo_t, hi_t = 0, max_steps - q
            if not _crosses(v[i, c], r[c], hi_t, ko, size, steady[i, k], base[i, k], rate,
                            start, end, t0 + q):
                continue   # not by max_steps: stays inf
            while hi_t - lo_t > 1:
                mid = (lo_t + hi_t) // 2
                if _crosses(v[i, c], r[c], mid, ko, size, steady[i, k], base[i, k], rate,
                            start, end, t0 + q):
                    hi_t = mid
                else:
                    lo_t = mid
            out[i, c] = q + hi_t
    return True


@njit(cache=True, inline="always")
def _crosses(v, r, t, ko, size, steady, base, rate, start, end, s0):  # pragma: no cover
    s = s0 + t
    decay = base * rate ** (s - start) if s < end else 0.0
    return (1.0 - r**t * v) / ko * size > 2.0 * (steady + decay)


def detection_delay(lap: np.ndarray, ko: float, dt: float, steady: np.ndarray, decay: Decay,
                    size: float, start: int = 0, max_steps: int = MAX_RESPONSE_STEPS,
                    robots: np.ndarray | None = None) -> np.ndarray:
    """Guaranteed isolation delay (steps) ``[observer, robot]`` of a constant fault of norm
    ``size`` (m/s) from step ``start``, with thresholds ``steady + decay``; (m, m), or
    (m, len(robots)) for the faulty robots' positions ``robots`` only.

    A unit constant fault on l adds ``G[q, i, l] = dt sum_{p<q} W[p, i, l] = (1 - F_l^q 1)_i
    / k_o`` to ``r[i, l]`` q steps later (telescoping ``W[p] = A_l F_l^p 1``; ``G -> 1/k_o``,
    the steady signature ``phi / k_o``). Observer i isolates l once that part exceeds twice
    the threshold (eq. 27's argument: the rest of the residual stays under one threshold).
    The recursion streams (no ``steps x m x m`` table, ``O(nnz)`` per robot and step); inf
    where no crossing by ``max_steps``, and at once where ``size / k_o <= 2 steady`` and
    every ``F_l`` is nonnegative (then ``|G| <= 1 / k_o`` at every step). A large team's
    slow pairs are finished in closed form (:func:`_fault_crossing`): exact steps for every
    pair that crosses within :data:`FINISH_AFTER` steps, an upper bound for the others.
    """
    m = lap.shape[0]
    cols = np.arange(m) if robots is None else np.asarray(robots, dtype=np.int64)
    never = np.zeros((m, len(cols)), dtype=bool)
    if nonnegative_steps(lap, ko, dt):
        never = size / ko <= 2.0 * steady[:, cols]
    finish = nonnegative_steps(lap, ko, dt)
    return _fault_crossing(LapCSR(*_csr(lap)), cols, dt * ko, ko, float(size),
                           np.ascontiguousarray(steady, dtype=float), decay.term(), int(start),
                           int(max_steps), np.ascontiguousarray(never), finish)
