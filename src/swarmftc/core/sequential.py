"""Sequential tests on the residuals: CUSUM and GLR on each residual's own innovations
(MATH.md, "Quickest detection limit"; Lorden 1971, Lai 1998, Willsky and Jones 1976).

For robot ``k`` and one axis, observer ``i``'s residual about ``k`` is the output of a
known linear system driven by robot k's measurement noise ``eta`` (std ``sigma``;
:mod:`~swarmftc.core.errordynamics`):

    z(s+1) = F_k z(s) + b eta(s),   r_i(s) = c_i^T z(s) + d_i eta(s),
    F_k = I - dt k_o A_k,  b = -dt k_o e_k,  c_i = A_k^T e_i,  d_i = delta_ik.

Its one-step predictor (the steady Kalman filter of that model, :func:`whitening`) turns
``r_i`` into innovations ``e_i = r_i - c_i^T zh``, white with variance ``S`` (the
Kolmogorov-Szego variance of ``r_i``). The transfer function has a zero at 1 (a constant
in ``eta`` never shows in a residual), so the predictor keeps one mode ``lambda`` at or
just under 1: a transient the residual carried before the test starts leaves ``beta
lambda^u`` in ``e``. The test therefore regresses that out recursively: with ``x_u =
lambda^u``, ``(e_u - betah_(u-1) x_u) / sqrt(1 + x_u^2 / sum_(<u) x^2)`` is again white
with the same variance and exactly free of it (for ``lambda = 1``, Helmert's running mean).

A constant fault ``phi`` (m/s) on ``k`` from step ``tau`` adds ``phi_a rho(s - tau)`` to
axis ``a`` of the normalised innovations; ``rho`` grows about linearly (the fault is a
ramp in ``eta``'s place). The test uses the affine ``rhoh(j) = p + q j`` fitted to it (any
deterministic shape keeps the false-alarm guarantee below; the fit only costs power). For a
change ``L`` samples ago it has ``D = sum_j rhoh(j) e(tau + j)`` (n,) and ``C = sum_j
rhoh(j)^2``, from two running prefix sums in O(1), over a geometric grid of lags:

- ``cusum``: the likelihood ratio of a fault of norm ``nu`` (``fdi.design_fault``), mixed
  over its direction: ``log Lambda = -nu^2 C / 2 + log E_u exp(nu u.D)``;
- ``glr``: mixed over direction and magnitude (a Gaussian prior of std ``c_j`` per axis,
  each of :data:`GLR_SCALES`): ``max_j c_j^2 |D|^2 / (2 (1 + c_j^2 C)) - n/2 log(1 +
  c_j^2 C)``.

Each ``Lambda_tau`` is a mean-one martingale before any fault, so the Shiryaev-Roberts sum
over every change time, ``R_t``, has ``R_t - t`` a martingale, and the rule that stops when
``max log Lambda >= log A`` (a subset of change times, any lag grid) has a mean time to a
false alarm of at least ``A`` samples (``A`` times the number of scales for ``glr``).
``A`` is set from ``fdi.false_alarm_rate`` per robot-hour with the robot's ``m`` tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .errordynamics import a_matrix
from .thresholds import SECONDS_PER_HOUR

TESTS = ("threshold", "cusum", "glr")
GLR_SCALES = (0.003, 0.01, 0.03, 0.1, 0.3, 1.0)  # prior std of a fault per axis, m/s
FINE_LAGS = 8          # lags 1..FINE_LAGS are all tested; then a geometric grid
LAG_RATIO = 1.15       # ratio of the geometric lag grid
STRIDE_DIVISOR = 16    # a lag L is tested every ~L / STRIDE_DIVISOR steps (a power of two)
RING = 2 * STRIDE_DIVISOR  # prefix sums kept per stride level (a power of two > L / stride)
FLOOR_REL = 1e-6       # the model takes each residual to carry white noise of this
FLOOR_ABS = 1e-12      # much (x its std, and m at least): rounding, and a regular Riccati
SIGNATURE_SAMPLES = 400  # samples of a fault's exact signature the affine fit is taken over
ARM_FRACTION = 1e-4    # the test starts once the initial term is below this (x residual std)
SETTLE = 1e-6          # ... and the predictor's own transients have decayed by this
ENERGY_GROUP = 4       # lags of one stride an energy bound may skip at once (energy_groups)
ENERGY_HEADROOM = 1.5  # a group is gated if its energy limit is this x its mean, or more
ENERGY_MARGIN = 1e-6   # the bound's relative margin over rounding


def lag_grid(window: int) -> tuple[np.ndarray, np.ndarray]:
    """Lags (samples since a change, L >= 1) the tests look at, up to ``window``, and the
    stride in samples at which each is tested: every lag up to :data:`FINE_LAGS`, then a
    geometric grid of ratio :data:`LAG_RATIO`; the stride, the power of two at or under
    ``L / STRIDE_DIVISOR`` (at least 1), and each lag a multiple of its stride (rounded
    down), so that ``L / stride < RING``: a lag at stride ``2^r`` needs only the prefix sums
    at every ``2^r``-th sample, the last :data:`RING` of them (:func:`sequential_row`)."""
    lags = list(range(1, min(FINE_LAGS, window) + 1))
    x = float(FINE_LAGS)
    while True:
        x *= LAG_RATIO
        lag = round(x)
        if lag > window:
            break
        if lag > lags[-1]:
            lags.append(lag)
    if lags[-1] < window:
        lags.append(window)
    raw = np.array(lags, dtype=np.int64)
    stride = (2 ** np.floor(np.log2(np.maximum(1, raw // STRIDE_DIVISOR)))).astype(np.int64)
    lags_out, stride_out = [], []
    for lag, st in zip((raw // stride) * stride, stride):
        if not lags_out or lag > lags_out[-1]:
            lags_out.append(int(lag))
            stride_out.append(int(st))
    return np.array(lags_out, dtype=np.int64), np.array(stride_out, dtype=np.int64)


def ring_levels(stride: np.ndarray) -> int:
    """Levels of the prefix-sum ring for the strides ``stride`` (powers of two): one per
    stride ``1, 2, 4, ...`` up to the largest."""
    return int(np.log2(stride.max())) + 1 if len(stride) else 0


@dataclass(frozen=True)
class Whitening:
    """The innovation model of one residual (observer ``i`` about robot ``k``, per axis).

    gain (m,): the predictor's gain; variance: innovation variance ``S`` (m^2);
    signature (J,): the fault's signature in the normalised innovations per m/s (exact,
    ``J`` samples); fit (2,): the affine ``p + q j`` the test uses; settle: steps after
    which the predictor's own transients (other than the mode at 1) are below
    :data:`SETTLE`; mode: the predictor's slowest mode (at or just under 1), along which a
    transient before the test leaves ``beta mode^t`` in the innovations.
    """

    gain: np.ndarray
    variance: float
    signature: np.ndarray
    fit: np.ndarray
    settle: int
    mode: float


def whitening(lap: np.ndarray, ko: float, dt: float, std: float, k: int, i: int,
              samples: int = SIGNATURE_SAMPLES, floor: float | None = None) -> Whitening:
    """The steady one-step predictor of ``r_i`` about ``k`` (module docstring) and the
    signature of a constant fault in its innovations over ``samples`` steps; the model
    adds white noise of std ``floor`` (m; default :data:`FLOOR_REL` times ``std``) to the
    residual (rounding: what no computed residual is free of, and what keeps the Riccati
    equation regular)."""
    if floor is None:
        floor = FLOOR_REL * std
    a = a_matrix(lap, k)
    m = len(a)
    f = np.eye(m) - dt * ko * a
    b = np.zeros((m, 1))
    b[k, 0] = -dt * ko
    c = a[i][:, None]
    d = 1.0 if i == k else 0.0
    q = std ** 2 * (b @ b.T)
    r = np.array([[std ** 2 * d * d + floor ** 2]])
    cross = std ** 2 * d * b
    p = riccati(f, c[:, 0], q, float(r[0, 0]), cross[:, 0])
    s = float(c[:, 0] @ p @ c[:, 0] + r[0, 0])
    gain = (f @ p @ c[:, 0] + cross[:, 0]) / s
    closed = f - np.outer(gain, c[:, 0])
    mags = np.sort(np.abs(np.linalg.eigvals(closed)))
    mode = float(mags[-1])        # the mode at (or next to) 1: the test regresses it out
    slow = float(mags[-2]) if m > 1 else 0.0
    settle = 0 if slow <= 0 else math.ceil(math.log(SETTLE) / math.log(slow))
    # the fault's signature: residual g (per m/s, z driven by dt 1), through the predictor
    rho = np.zeros(samples)
    z = np.zeros(m)
    zh = np.zeros(m)
    for j in range(samples):
        e = c[:, 0] @ z - c[:, 0] @ zh
        rho[j] = e
        zh = f @ zh + gain * e
        z = f @ z + dt
    rho /= math.sqrt(s)
    jj = np.arange(samples, dtype=float)
    fit = np.linalg.lstsq(np.stack([np.ones(samples), jj], axis=1), rho, rcond=None)[0]
    return Whitening(gain, s, rho, fit, settle, mode)


DOUBLING_STEPS = 200   # most doubling steps of the Riccati equation
DOUBLING_TOL = 1e-12   # relative change of the solution at which the doubling stops


def riccati(f: np.ndarray, c: np.ndarray, q: np.ndarray, r: float,
            cross: np.ndarray) -> np.ndarray:
    """The one-step predictor's error covariance ``P`` (m, m) of ``z(s+1) = F z + w``,
    ``y = c^T z + v`` (``E ww^T = q``, ``E v^2 = r > 0``, ``E w v = cross``): the
    stabilising solution of the filter Riccati equation by the structure-preserving doubling
    algorithm (Chu, Fan, Lin and Wang 2004), which converges where the residual's zero at 1
    puts the pencil's eigenvalues next to the unit circle (quadratically off it)."""
    m = len(f)
    a = (f - np.outer(cross / r, c)).T          # the cross term removed, control form
    g = np.outer(c, c) / r
    h = q - np.outer(cross, cross) / r
    eye = np.eye(m)
    for _ in range(DOUBLING_STEPS):
        w = np.linalg.solve(eye + g @ h, eye)
        a_w = a @ w
        h_new = h + a.T @ h @ w @ a
        g = g + a_w @ g @ a.T
        a = a_w @ a
        done = np.abs(h_new - h).max() <= DOUBLING_TOL * np.abs(h_new).max()
        h = 0.5 * (h_new + h_new.T)
        if done:
            return h
    raise ArithmeticError("the predictor's Riccati equation did not converge")


def log_threshold(rate_per_hour: float, dt: float, tests: int, kind: str) -> float:
    """``log A``: each of a robot's ``tests`` tests has a mean time to a false alarm of at
    least ``A`` samples when together they may raise ``rate_per_hour``; ``glr`` adds the
    log of its number of scales (module docstring)."""
    log_a = math.log(tests * SECONDS_PER_HOUR / (rate_per_hour * dt))
    return log_a + (math.log(len(GLR_SCALES)) if kind == "glr" else 0.0)


@njit(cache=True)
def log_sphere_mean(x, n):  # pragma: no cover - compiled
    """``log E exp(x u_1)`` over ``u`` uniform on the unit sphere of R^n (n = 1, 2, 3):
    ``log cosh x``, ``log I_0(x)``, ``log(sinh x / x)``; x >= 0."""
    if n == 1:
        return x + math.log1p(math.exp(-2.0 * x)) - math.log(2.0)
    if n == 3:
        if x < 1e-4:
            return x * x / 6.0
        return x + math.log1p(-math.exp(-2.0 * x)) - math.log(2.0 * x)
    # log I_0 (Abramowitz and Stegun 9.8.1, 9.8.2; relative error below 2e-7)
    if x < 3.75:
        t = (x / 3.75) ** 2
        return math.log(1.0 + t * (3.5156229 + t * (3.0899424 + t * (1.2067492 + t * (
            0.2659732 + t * (0.0360768 + t * 0.0045813))))))
    t = 3.75 / x
    poly = (0.39894228 + t * (0.01328592 + t * (0.00225319 + t * (-0.00157565 + t * (
        0.00916281 + t * (-0.02057706 + t * (0.02635537 + t * (-0.01647633
                                                                 + t * 0.00392377))))))))
    return x - 0.5 * math.log(x) + math.log(poly)


@njit(cache=True, inline="always")
def cusum_log_ratio(dd, curv, nu, n):  # pragma: no cover - compiled
    """cusum's ``log Lambda`` for a change with ``|D|^2 = dd`` and ``C = curv``: a fault of
    norm ``nu`` (m/s) mixed over its direction in R^n (module docstring)."""
    return -0.5 * nu * nu * curv + log_sphere_mean(nu * math.sqrt(dd), n)


@njit(cache=True, inline="always")
def lag_axis_term(d0, d1, p, q, start):  # pragma: no cover - compiled
    """One axis of ``D = sum_j (p + q j) e(tau + j)`` for a change ``L`` samples ago, from
    the prefix sums' differences over those samples, ``d0`` (of ``e``) and ``d1`` (of ``v
    e``), with ``start = v - L + 1`` the first sample's index (:func:`sequential_row`)."""
    return p * d0 + q * (d1 - start * d0)


@njit(cache=True, inline="always")
def lag_log_ratio(plans, p, i, k, g, dd, n):  # pragma: no cover - compiled
    """The test's ``log Lambda`` (``plans.det_kind`` 1: cusum, 2: glr) of lag ``g`` for
    observer ``i`` about robot ``k`` under roster plan ``p``, with ``|D|^2 = dd``, in ``n``
    axes (:func:`sequential_row`, once a lag's simple bound reaches the threshold)."""
    if plans.det_kind == 1:
        return cusum_log_ratio(dd, plans.det_curv[p, i, k, g], plans.det_design, n)
    val = -np.inf
    for j in range(plans.det_alpha.shape[4]):
        y = plans.det_alpha[p, i, k, g, j] * dd - plans.det_beta[p, i, k, g, j]
        if y > val:
            val = y
    return val


@njit(cache=True)
def record_statistics(stat, limit, armed, track, cols, out_stat,
                      out_limit):  # pragma: no cover - compiled
    """What a recording shows of one observer's sequential tests (the same in every
    backend): ``out_stat[c]``, ``out_limit[c]`` the statistic ``stat`` (m,) and threshold
    ``limit`` (m,) about the robot at position ``cols[c]``, NaN while the thresholds decide
    (not ``armed``) or off its roster ``track`` (m,). A lag whose simple bound is under the
    threshold counts with that bound (glr) or with ``limit |D|^2`` over the ``|D|^2`` at
    which the bound reaches the threshold (cusum), and a group of short lags that its
    energy bound clears with ``limit E B``, not the exact log ratio
    (:func:`sequential_row`): so the statistic is exact wherever it reaches the
    threshold."""
    for c in range(cols.shape[0]):
        k = cols[c]
        live = armed and track[k]
        out_stat[c] = stat[k] if live else np.nan
        out_limit[c] = limit[k] if live else np.nan


@njit(cache=True)
def cusum_log_ratios(dd, curv, nu, n):  # pragma: no cover - compiled
    """:func:`cusum_log_ratio` of arrays ``dd``, ``curv`` (G,) (for :func:`log_ratio`)."""
    out = np.empty(dd.shape[0])
    for g in range(dd.shape[0]):
        out[g] = cusum_log_ratio(dd[g], curv[g], nu, n)
    return out


def signature_curvature(fit: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """``C(L) = sum_(j < L) (p + q j)^2`` (..., G) of the affine signatures ``fit`` (..., 2)
    (``p``, ``q``) at the lags ``lags`` (G,) >= 1 (samples)."""
    if not len(lags):
        return np.zeros((*fit.shape[:-1], 0))
    j = np.arange(int(lags.max()), dtype=float)
    shape = fit[..., :1] + fit[..., 1:] * j
    return np.cumsum(shape * shape, axis=-1)[..., lags - 1]


def group_bounds(curv: np.ndarray, gate: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Per lag group ``[first, end)`` of ``groups`` (Q, 2), the bound ``B`` (..., Q) on
    ``|D|^2 gate`` per unit of the energy ``E = sum |e|^2`` of the normalised innovations
    over the group's longest lag: ``|D_a|^2 <= C E_a`` on each axis (Cauchy-Schwarz), and
    ``E`` grows with the lag, so ``B = max C gate`` over the group's lags (``curv``,
    ``gate`` (..., G)), with :data:`ENERGY_MARGIN` over rounding. Where ``E B`` is under
    1, no lag of the group can reach the threshold (:func:`sequential_row`)."""
    prod = curv * gate
    out = np.zeros((*prod.shape[:-1], len(groups)))
    for h, (first, end) in enumerate(groups):
        out[..., h] = prod[..., first:end].max(axis=-1)
    return out * (1.0 + ENERGY_MARGIN)


def energy_groups(lags: np.ndarray, stride: np.ndarray, curv: np.ndarray, gate: np.ndarray,
                  dim: int) -> np.ndarray:
    """The lag groups (Q, 2) int64, ``[first, end)`` indices into ``lags`` (G,), that
    :func:`sequential_row` checks against one energy bound (:func:`group_bounds`) before
    it looks at their lags: runs of at most :data:`ENERGY_GROUP` lags of one ``stride``
    from the shortest on, as long as a group's energy limit ``1 / B`` (the worst of the
    full roster's ``curv``, ``gate`` (m, m, G)) is at least :data:`ENERGY_HEADROOM` times
    the energy's mean with no fault (``dim`` per sample): where it is less, the bound
    would seldom skip the group and checking it costs more than it saves."""
    out: list[tuple[int, int]] = []
    g = 0
    while g < len(lags):
        end = g + 1
        while end < len(lags) and end - g < ENERGY_GROUP and stride[end] == stride[g]:
            end += 1
        bound = float(group_bounds(curv, gate, np.array([[g, end]]))[..., 0].max())
        if bound <= 0 or 1.0 / bound < ENERGY_HEADROOM * dim * lags[end - 1]:
            break
        out.append((g, end))
        g = end
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def glr_coefficients(curv: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """glr's ``log Lambda = max_j alpha_j |D|^2 - beta_j`` (module docstring): ``alpha``,
    ``beta`` (..., S) for the curvatures ``curv`` (...) and each of :data:`GLR_SCALES`."""
    scales = np.array(GLR_SCALES) ** 2
    alpha = scales / (2.0 * (1.0 + scales * curv[..., None]))
    beta = 0.5 * dim * np.log1p(scales * curv[..., None])
    return alpha, beta


def log_ratio(dd: np.ndarray, curv: np.ndarray, kind: str, dim: int,
              nu: float = 0.0) -> np.ndarray:
    """The test's ``log Lambda`` (G,) for changes with ``|D|^2 = dd`` and ``C = curv`` (G,):
    what the compiled :func:`sequential_row` computes per lag (``kind`` "cusum" with the
    fault norm ``nu`` m/s, or "glr")."""
    if kind == "cusum":
        return cusum_log_ratios(np.asarray(dd, dtype=float), np.asarray(curv, dtype=float),
                                float(nu), int(dim))
    alpha, beta = glr_coefficients(np.asarray(curv, dtype=float), dim)
    return np.max(alpha * np.asarray(dd, dtype=float)[..., None] - beta, axis=-1)


def roster_detector(lap: np.ndarray, pos: np.ndarray, m: int, ko: float, dt: float,
                    std: float, variance: np.ndarray, kind: str, lags: np.ndarray,
                    rate_per_hour: float, dim: int, nu: float = 0.0) -> dict:
    """One roster's :class:`~swarmftc.core.records.Detector` rows, full size ``m`` (the
    live robots at positions ``pos``; ``lap`` and ``variance`` (per axis, m^2) theirs;
    ``nu``: cusum's fault norm, m/s): ``deg`` (the roster's in-degrees), ``gain``,
    ``inv_std``, ``fit``, ``mode``, ``curv``, ``gate``, ``alpha``, ``beta``, ``limit`` and
    ``settle`` (steps, the slowest predictor's)."""
    ml = len(pos)
    deg = np.zeros(m)
    deg[pos] = np.diag(lap)
    gain = np.zeros((m, m, m))
    inv = np.zeros((m, m))
    fit = np.zeros((m, m, 2))
    mode = np.zeros((m, m))
    settle = 0
    for k in range(ml):
        for i in range(ml):
            floor = max(FLOOR_REL * math.sqrt(max(variance[i, k], 0.0)), FLOOR_ABS)
            w = whitening(lap, ko, dt, std, k, i, floor=floor)
            gain[pos[i], pos[k], pos] = w.gain
            inv[pos[i], pos[k]] = 1.0 / math.sqrt(w.variance)
            fit[pos[i], pos[k]] = w.fit
            mode[pos[i], pos[k]] = w.mode
            settle = max(settle, w.settle)
    curv = signature_curvature(fit, lags)           # (m, m, G)
    if kind == "glr":
        alpha, beta = glr_coefficients(curv, dim)
    else:
        alpha = beta = np.zeros((m, m, len(lags), 0))
    limit = np.full(m, np.inf)
    cut = log_threshold(rate_per_hour, dt, ml, kind)
    limit[pos] = cut
    with np.errstate(divide="ignore"):   # |D|^2 at which the simple bound reaches cut
        reach = 2.0 * cut * curv if kind == "glr" else ((cut + 0.5 * nu ** 2 * curv) / nu) ** 2
        gate = np.where(curv > 0, 1.0 / reach, 0.0)
    return {"deg": deg, "gain": gain, "inv_std": inv, "fit": fit, "mode": mode, "curv": curv,
            "gate": gate, "alpha": alpha, "beta": beta, "limit": limit, "settle": settle}


def arm_step(decay, std: np.ndarray, horizon: int) -> int:
    """First step from which the initial-error term ``decay``
    (:class:`~swarmftc.core.envelope.Decay`, m) stays under :data:`ARM_FRACTION` of each
    residual's std ``std`` (m, m) (NaN off the roster), looked for up to ``horizon``."""
    live = np.isfinite(std)
    grid = np.arange(0, horizon + 1, 10)
    for chunk in np.array_split(grid, max(1, len(grid) // 1000)):
        vals = np.abs(decay.series(chunk))[:, live] / std[live]
        ok = np.flatnonzero(vals.max(axis=1) <= ARM_FRACTION)
        if len(ok):
            return int(chunk[ok[0]])
    return horizon


__all__ = ["GLR_SCALES", "TESTS", "Whitening", "arm_step", "cusum_log_ratio", "energy_groups",
           "glr_coefficients", "group_bounds", "lag_axis_term", "lag_grid", "lag_log_ratio",
           "log_ratio", "log_sphere_mean", "log_threshold", "record_statistics", "restart_test",
           "roster_detector", "sequential_row", "signature_curvature", "whitening"]


@njit(cache=True, inline="always")
def sequential_row(s, slot, col, own, nxt, track, fdi, plans, pid, team,
                   tmp):  # pragma: no cover - compiled
    """One observer's sequential tests at step ``s`` (module docstring); returns True if
    they decide this period (armed), with the statistics in ``fdi.seq_stat[slot]``.

    own, nxt (m, n) m: its estimate row before and after this period's update (the
    residual is ``(nxt - own) / (dt k_o)``, eq. 6); track (m,): its roster; fdi, plans: the
    records :class:`~swarmftc.core.records.Schedule` (its ``seq_*`` state) and
    :class:`~swarmftc.core.records.Plans` (its ``det_*`` constants); pid: its roster plan;
    team: the graph (``F_k`` is applied through it) and gains; tmp (m, n): scratch.

    The prefix sums ``P`` are kept by step: level 0 holds ``P`` after step ``s`` at slot
    ``s & mask``, level ``r`` at every ``2^r``-th step; a lag of stride ``2^r`` is tested
    at the steps ``2^r`` divides (each trial of a batch at the same steps, whatever its
    restarts). A test starts from a zeroed ring and its first sample (``u = 0``) writes no
    ``P``, so the slot before its first ``w`` reads ``P(-1) = 0``; a lag needs ``L <= u``,
    and ``L / stride < RING`` keeps its old slot from being overwritten.

    Only the comparison with the threshold matters, so a lag whose simple upper bound
    (``|D|^2 / 2C`` for glr, ``nu |D| - nu^2 C / 2`` for cusum) is under the threshold is
    not evaluated: that is ``|D|^2 * gate < 1`` (``det_gate``), and below the threshold
    the value kept is ``limit |D|^2 gate``, under it (for glr, the bound itself). Before
    the lags of a group (``det_groups``), one bound covers them all: the energy ``E`` of
    the innovations over its longest lag (the third prefix sum), with ``E B < 1``
    (``det_energy``, :func:`group_bounds`); then the value kept for the group is ``limit E
    B``, and none of its lags is looked at.
    """
    zh, total, counts, sums = (fdi.seq_zh[slot], fdi.seq_total[slot], fdi.seq_count[slot],
                               fdi.seq_sums[slot])
    power, mode = fdi.seq_power[slot], plans.det_mode[pid, col]
    stat, held = fdi.seq_stat[slot], fdi.seq_held[slot]
    armed = s >= fdi.seq_arm_at[slot]
    deg, gain, inv = plans.det_deg[pid], plans.det_gain[pid, col], plans.det_inv_std[pid, col]
    ptr, idx, dtko = team.ptr, team.idx, team.dt * team.ko
    inv_dtko = 1.0 / dtko
    limit = fdi.seq_limit[slot]
    fit, gate = plans.det_fit[pid, col], plans.det_gate[pid, col]
    lags, stride, groups = plans.det_lags, plans.det_stride, plans.det_groups
    energy = plans.det_energy[pid, col]
    m = track.shape[0]
    n = own.shape[1]
    levels = sums.shape[1]
    mask = sums.shape[2] - 1   # RING slots per level, a power of two
    for k in range(m):
        if not track[k]:
            stat[k] = -np.inf
            continue
        u = counts[k]     # samples of this test since it (re)started
        v = u - 1         # P(v), the prefix sum of samples 0..v, is at level 0's slot s
        cur = s & mask    # (slots by step, not by sample: the same for every trial of a
        prev = (s - 1) & mask   # batch, restarted or not, which the SIMD lanes use)
        # the lags tested now: those whose stride (a power of two, nondecreasing) divides
        # s, and that reach back no further than the first sample: a prefix of the grid
        top = 0
        while top < lags.shape[0] and lags[top] <= u and (s & (stride[top] - 1)) == 0:
            top += 1
        zk = zh[k]
        for i2 in range(m):   # tmp = F_k zh = zh - dt k_o (L zh + e_k zh_k), on the roster
            if not track[i2]:
                continue
            c = deg[i2] + (1.0 if i2 == k else 0.0)
            for a in range(n):
                tmp[i2, a] = c * zk[i2, a]
            for jj in range(ptr[i2], ptr[i2 + 1]):
                j = idx[jj]
                if track[j]:
                    for a in range(n):
                        tmp[i2, a] -= zk[j, a]
            for a in range(n):
                tmp[i2, a] = zk[i2, a] - dtko * tmp[i2, a]
        x = power[k, 0] * mode[k] if u > 0 else 1.0   # the slow mode's regressor mode^u
        sxx = power[k, 1]
        # less the slow mode fitted to what came before: still white (u > 0)
        coef = x / sxx if u > 0 else 0.0
        norm = inv[k] / math.sqrt(1.0 + x * coef) if u > 0 else 0.0
        for a in range(n):
            e = ((nxt[k, a] - own[k, a]) - (zk[col, a] - tmp[col, a])) * inv_dtko
            for i2 in range(m):
                if track[i2]:
                    zk[i2, a] = tmp[i2, a] + gain[k, i2] * e
            if not armed:
                continue
            if u > 0:
                w = (e - total[k, a] * coef) * norm
                sums[k, 0, cur, 0, a] = sums[k, 0, prev, 0, a] + w   # P(-1) = 0 (below)
                sums[k, 0, cur, 1, a] = sums[k, 0, prev, 1, a] + v * w
                sums[k, 0, cur, 2, a] = sums[k, 0, prev, 2, a] + w * w
            total[k, a] += x * e
        if armed and u > 0:   # level r keeps P at every 2^r-th s: at slot (s >> r) & mask
            r = 1
            while r < levels and (s & ((1 << r) - 1)) == 0:
                slot_r = (s >> r) & mask
                for c in range(sums.shape[3]):
                    for a in range(n):
                        sums[k, r, slot_r, c, a] = sums[k, 0, cur, c, a]
                r += 1
        if armed:
            power[k, 0] = x
            power[k, 1] = sxx + x * x
            counts[k] = u + 1
        if armed and u > 0:
            p, q = fit[k, 0], fit[k, 1]
            cut = limit[k]
            r = 0   # the levels tested now start again
            while r < levels and (s & ((1 << r) - 1)) == 0:
                held[k, r] = -np.inf
                r += 1
            r = 0
            h = 0   # the next lag group
            g = 0
            while g < top:
                lag = lags[g]
                while (1 << r) < stride[g]:
                    r += 1
                if h < groups.shape[0] and groups[h, 0] == g:   # a group's energy bound
                    end = groups[h, 1]
                    old = ((s - lags[end - 1]) >> r) & mask   # (before the first sample:
                    en = 0.0                                  # P(-1) = 0, as below)
                    for a in range(n):
                        en += sums[k, 0, cur, 2, a] - sums[k, r, old, 2, a]
                    val = cut * en * energy[k, h]
                    h += 1
                    if val < cut:   # no lag of the group reaches the threshold
                        if val > held[k, r]:
                            held[k, r] = val
                        g = end
                        continue
                start = v - lag + 1.0
                old = ((s - lag) >> r) & mask   # P(v - lag) at level r (s - lag: a multiple
                dd = 0.0                        # of 2^r, as lag and s are)
                for a in range(n):
                    da = lag_axis_term(sums[k, 0, cur, 0, a] - sums[k, r, old, 0, a],
                                       sums[k, 0, cur, 1, a] - sums[k, r, old, 1, a], p, q,
                                       start)
                    dd += da * da
                val = cut * dd * gate[k, g]
                if val >= cut:   # the simple bound reaches the threshold: the statistic
                    val = lag_log_ratio(plans, pid, col, k, g, dd, n)
                if val > held[k, r]:
                    held[k, r] = val
                g += 1
        best = -np.inf   # each lag at its last test (-inf before any: not armed, restarted)
        for r in range(levels):
            if held[k, r] > best:
                best = held[k, r]
        stat[k] = best
    return armed


@njit(cache=True, inline="always")
def restart_test(fdi, slot, k):  # pragma: no cover - compiled
    """Observer ``slot``'s test of robot ``k`` starts again (its predictor runs on): after
    an isolation, so that a grace decision weighs only what came since (a fault that has
    stopped leaves a step in the innovations, which the restarted regression absorbs).
    Its statistic stays this period's (what it decided on, and what a recording shows); the
    next period's starts from no lag (``-inf``)."""
    fdi.seq_count[slot, k] = 0
    for a in range(fdi.seq_total.shape[2]):
        fdi.seq_total[slot, k, a] = 0.0
    fdi.seq_power[slot, k, 0] = 0.0
    fdi.seq_power[slot, k, 1] = 0.0
    for r in range(fdi.seq_held.shape[2]):
        fdi.seq_held[slot, k, r] = -np.inf
    sums = fdi.seq_sums[slot, k]
    for r in range(sums.shape[0]):
        for c in range(sums.shape[1]):
            for b in range(sums.shape[2]):
                for a in range(sums.shape[3]):
                    sums[r, c, b, a] = 0.0
