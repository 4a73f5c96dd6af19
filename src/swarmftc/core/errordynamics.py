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

import numpy as np
from numba import njit

from ..errors import DesignError
from .links import delivered


def a_matrix(lap: np.ndarray, k: int) -> np.ndarray:
    """``A_k = L + e_k e_k^T`` (m, m) as a dense matrix."""
    a = lap.copy()
    a[k, k] += 1.0
    return a


def spectral_abscissa(lap: np.ndarray) -> float:
    """``min_k min Re eig(A_k)`` (1/s per unit gain); positive iff all ``-A_k`` are Hurwitz."""
    m = lap.shape[0]
    return float(min(np.linalg.eigvals(a_matrix(lap, k)).real.min() for k in range(m)))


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


def _csr(lap: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """In-degrees (m,) and in-neighbour CSR (ptr, idx) of a dense Laplacian."""
    deg = np.ascontiguousarray(np.diag(lap), dtype=np.float64)
    rows, cols = np.nonzero(lap - np.diag(np.diag(lap)))
    ptr = np.zeros(lap.shape[0] + 1, dtype=np.int64)
    np.add.at(ptr, rows + 1, 1)
    return deg, np.cumsum(ptr), cols.astype(np.int64)


@njit(cache=True)
def _a_times(deg, ptr, idx, v, out):  # pragma: no cover - compiled
    """out[:, k] = A_k v[:, k] for a Laplacian given as in-degrees and CSR; O(m nnz)."""
    m = v.shape[0]
    for i in range(m):
        for k in range(m):
            out[i, k] = deg[i] * v[i, k]
        for jj in range(ptr[i], ptr[i + 1]):
            j = idx[jj]
            for k in range(m):
                out[i, k] -= v[j, k]
    for k in range(m):
        out[k, k] += v[k, k]


@njit(cache=True, nogil=True)
def _initial_table(deg, ptr, idx, dt_ko, tol, max_steps):  # pragma: no cover - compiled
    m = deg.shape[0]
    v = np.ones((m, m))
    w = np.empty((m, m))
    out = np.empty((1024, m, m))
    count = 0
    for _ in range(max_steps):
        _a_times(deg, ptr, idx, v, w)
        if count == out.shape[0]:
            grown = np.empty((2 * count, m, m))
            grown[:count] = out
            out = grown
        out[count] = w
        count += 1
        if np.max(np.abs(w)) < tol:
            return out[:count], True
        v -= dt_ko * w  # F_k v = v - dt k_o A_k v
    return out[:count], False


@njit(cache=True, nogil=True)
def _variance_sum(deg, ptr, idx, dt_ko, std, process, rtol,
                  max_steps):  # pragma: no cover - compiled
    m = deg.shape[0]
    v = np.eye(m) * (dt_ko * std)
    w = np.empty((m, m))
    acc = np.eye(m) * std**2
    pw = (process / (dt_ko * std)) ** 2   # v[:, k] / (dt k_o std) = F_k^s e_k
    for step in range(max_steps):
        _a_times(deg, ptr, idx, v, w)
        done = step >= m
        for i in range(m):
            for k in range(m):
                term = w[i, k] * w[i, k] + pw * v[i, k] * v[i, k]
                acc[i, k] += term
                if term > rtol * acc[i, k]:
                    done = False
        if done:
            return acc, True
        v -= dt_ko * w
    return acc, False


TABLE_BUDGET_BYTES = 512 * 2**20  # largest initial-response table a design may build


def initial_response(lap: np.ndarray, ko: float, dt: float, tol: float = 1e-8,
                     budget_bytes: int = TABLE_BUDGET_BYTES,
                     horizon: int | None = None) -> np.ndarray:
    """``W[s] = A_k F_k^s 1`` for every k, stacked (S, m, m) as ``[s, i, k]``; dimensionless.

    With every observer starting from the same estimate, the initial error is
    ``z_k(0) = 1 e_k^T`` and its part of the residual at step ``s`` is ``W[s, i, k] e_k``.
    The table stops once ``max |W| < tol`` (``W[0] = I``), or after ``horizon`` steps if
    given (the rows a run can use); a table that would exceed ``budget_bytes`` raises
    :class:`~swarmftc.errors.DesignError`.
    """
    m = lap.shape[0]
    max_steps = max(budget_bytes // (8 * m * m), 1)
    steps = max_steps if horizon is None else min(max_steps, max(int(horizon), 1))
    table, ok = _initial_table(*_csr(lap), dt * ko, tol, steps)
    if not ok and steps < max_steps:
        return table  # cut at the horizon, within budget
    if not ok:
        lam = ko * spectral_abscissa(lap) if m <= 200 else float("nan")
        raise DesignError(
            f"the observer's initial error decays too slowly for an exact threshold table "
            f"(slowest mode {lam:.3g} 1/s; more than {max_steps} steps of {m}x{m} would exceed "
            f"{budget_bytes / 2**20:.0f} MiB): use a better connected graph or "
            "fdi.thresholds = 'constant'")
    return table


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
                           nominal: np.ndarray, patterns: int = LOSSY_PATTERNS,
                           sigmas: float = LOSSY_SIGMAS) -> np.ndarray:
    """Envelope (S', m, m) of ``|W[s]|`` when links lose messages; ``loss`` (m, m) is the
    loss probability of link j -> i as ``[i, j]``, ``nominal`` the loss-free table.

    Not a bound: lost messages make ``W`` random, and the envelope is the elementwise
    ``|mean| + sigmas * std`` over ``patterns`` seeded realisations, never below the
    loss-free ``|W|``. Losses slow the decay, so the table is ``1 / (1 - p_max)^2`` longer.
    """
    deg, ptr, idx = _csr(lap)
    rows = np.repeat(np.arange(lap.shape[0]), np.diff(ptr))
    link_loss = np.ascontiguousarray(loss[rows, idx], dtype=np.float64)
    p_max = float(link_loss.max(initial=0.0))
    if p_max <= 0.0:
        return np.abs(nominal)
    steps = int(np.ceil(len(nominal) / (1.0 - p_max) ** 2))
    total = np.zeros((steps, *nominal.shape[1:]))
    square = np.zeros_like(total)
    for r in range(patterns):
        w = _lossy_initial(deg, ptr, idx, link_loss, dt * ko, steps, (1 << 62) + r)
        total += w
        square += w * w
    mean = total / patterns
    std = np.sqrt(np.maximum(square / patterns - mean * mean, 0.0))
    env = np.abs(mean) + sigmas * std
    env[: len(nominal)] = np.maximum(env[: len(nominal)], np.abs(nominal))
    return env


def fault_response(initial: np.ndarray, dt: float) -> np.ndarray:
    """``G[q, i, l]``: residual of observer i about l, q steps after a unit constant fault on l.

    ``G[q] = dt * sum_{p<q} W[p]`` (m/s of fault -> m of residual); ``G[0] = 0`` and
    ``G -> 1/k_o`` (the steady signature ``phi / k_o``). Shape (S+1, m, m).
    """
    cum = np.cumsum(initial, axis=0) * dt
    return np.concatenate([np.zeros((1, *initial.shape[1:])), cum])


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
                      max_steps: int = 5_000_000, process: float = 0.0) -> np.ndarray:
    """Stationary per-axis variance ``S[i, k]`` (m^2) of ``r[i, k]`` under white noise ``std``.

    Sum of the discrete Lyapunov series ``P_k = sum_s F_k^s b_k b_k^T F_k^sT`` with
    ``b_k = dt k_o std e_k``, then ``S_k = A_k P_k A_k^T + std^2 e_k e_k^T`` (diagonal only),
    for all k at once in O(m nnz) per step. Equal to ``scipy.linalg.solve_discrete_lyapunov``
    per k (tested).

    ``process`` (m per step, per axis): white model error, ``y_k`` moving by that much each
    period where the observers assume it still (a plant that does not give ``x' = u``
    exactly). It enters every observer's error about k alike, ``z_k += 1 e``, and since
    ``A_k 1 = e_k`` adds ``process^2 sum_s (F_k^s e_k)_i^2`` to ``S[i, k]``.
    """
    acc, ok = _variance_sum(*_csr(lap), dt * ko, std, process, rtol, max_steps)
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
    variance. Dense (m^3 per component and step): for rosters of tens of robots."""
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

    for k in range(m_n):
        _, f_old, q_old = model(lap_old, int(keep[k]))
        a_new, f_new, q_new = model(lap_new, k)
        d = _stationary(f_old, q_old)[np.ix_(keep, keep)] - _stationary(f_new, q_new)
        for t in range(max_steps):
            e = np.einsum("ij,jl,il->i", a_new, d, a_new)
            np.maximum(excess[:, k], e, out=excess[:, k])
            if np.all(np.abs(e) <= rtol * steady[:, k]):
                steps = max(steps, t)
                break
            d = f_new @ d @ f_new.T
        else:
            raise RuntimeError("the switched observer error does not settle")
    return excess, steps
