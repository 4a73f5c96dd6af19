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

With ``fdi.block = b`` a sample is the sum of ``b`` consecutive residuals: the output of
the lifted model at the block rate (:func:`lifted_model`: ``F_k^b``, the block's output row,
its ``b`` noise samples in state and output), whose predictor, signature and thresholds
follow as above with every count in samples of ``b`` periods.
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
    """The innovation model of one residual (observer ``i`` about robot ``k``, per axis),
    sampled as sums of ``block`` consecutive residuals (:func:`lifted_model`).

    gain (m,): the predictor's gain; variance: innovation variance ``S`` (m^2);
    lift (m, m): the state's transition over a block, ``F_k^block``; output (m,): the
    block sum's output row ``c_i^T sum_(t < block) F_k^t``; signature (J,): the fault's
    signature in the normalised innovations per m/s (exact, ``J`` samples); fit (2,): the
    affine ``p + q j`` the test uses; settle: samples after which the predictor's own
    transients (other than the mode at 1) are below :data:`SETTLE`; mode: the predictor's
    slowest mode (at or just under 1), along which a transient before the test leaves
    ``beta mode^t`` in the innovations.
    """

    gain: np.ndarray
    variance: float
    lift: np.ndarray
    output: np.ndarray
    signature: np.ndarray
    fit: np.ndarray
    settle: int
    mode: float


def lifted_model(f: np.ndarray, b: np.ndarray, c: np.ndarray, d: float,
                 block: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The model of the sums of ``block`` consecutive outputs of ``z(s+1) = F z + b eta``,
    ``y = c^T z + d eta`` (``eta`` white, unit variance; f (m, m), b, c (m,)), sampled at
    each block's first step: ``z' = F^block z + G w``, ``Y = c_b^T z + h^T w`` with ``w``
    the block's ``block`` noise samples. Returns ``F^block`` (m, m), ``c_b = (sum_(t <
    block) F^t)^T c`` (m,), ``G`` (m, block) (column ``u``: ``F^(block-1-u) b``) and ``h``
    (block,) (``h_u = d + c^T sum_(t < block-1-u) F^t b``); ``block = 1`` is the model
    itself."""
    lift, partial = block_powers(f, block)
    cb = partial[block - 1].T @ c
    g = np.stack([np.linalg.matrix_power(f, block - 1 - u) @ b for u in range(block)], axis=1)
    h = np.array([d + (c @ partial[block - 2 - u] @ b if u < block - 1 else 0.0)
                  for u in range(block)])
    return lift, cb, g, h


def block_powers(f: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
    """``F^block`` (m, m) and the partial sums ``sum_(t <= j) F^t`` (block, m, m)."""
    powers = [np.eye(len(f))]
    for _ in range(block):
        powers.append(f @ powers[-1])
    return powers[block], np.cumsum(np.stack(powers[:block]), axis=0)


def whitening(lap: np.ndarray, ko: float, dt: float, std: float, k: int, i: int,
              samples: int = SIGNATURE_SAMPLES, floor: float | None = None,
              block: int = 1) -> Whitening:
    """The steady one-step predictor of ``r_i`` about ``k`` (module docstring), sampled as
    sums of ``block`` residuals (:func:`lifted_model`), and the signature of a constant
    fault in its innovations over ``samples`` samples; the model adds white noise of std
    ``floor`` (m; default :data:`FLOOR_REL` times ``std``) to each residual (rounding: what
    no computed residual is free of, and what keeps the Riccati equation regular)."""
    if floor is None:
        floor = FLOOR_REL * std
    a = a_matrix(lap, k)
    m = len(a)
    f = np.eye(m) - dt * ko * a
    b = np.zeros(m)
    b[k] = -dt * ko
    c = a[i]
    d = 1.0 if i == k else 0.0
    lift, cb, g, h = lifted_model(f, b, c, d, block)
    q = std ** 2 * (g @ g.T)
    r = std ** 2 * float(h @ h) + block * floor ** 2
    cross = std ** 2 * (g @ h)
    p = riccati(lift, cb, q, r, cross)
    s = float(cb @ p @ cb + r)
    gain = (lift @ p @ cb + cross) / s
    closed = lift - np.outer(gain, cb)
    mags = np.sort(np.abs(np.linalg.eigvals(closed)))
    mode = float(mags[-1])        # the mode at (or next to) 1: the test regresses it out
    slow = float(mags[-2]) if m > 1 else 0.0
    settle = 0 if slow <= 0 else math.ceil(math.log(SETTLE) / math.log(slow))
    # the fault's signature: residual g (per m/s, z driven by dt 1 per step) summed over
    # each block, through the predictor; over a block z' = F^b z + drive and the sum is
    # c_b^T z + y0 (z at the block's first step)
    _, partial = block_powers(f, block)
    drive = partial[block - 1] @ np.full(m, dt)
    y0 = float(c @ partial[:block - 1].sum(axis=0) @ np.full(m, dt)) if block > 1 else 0.0
    rho = fault_signature(lift, gain, cb, drive, y0, samples) / math.sqrt(s)
    jj = np.arange(samples, dtype=float)
    fit = np.linalg.lstsq(np.stack([np.ones(samples), jj], axis=1), rho, rcond=None)[0]
    return Whitening(gain, s, lift, cb, rho, fit, settle, mode)


@njit(cache=True)
def fault_signature(lift, gain, cb, drive, y0, samples):  # pragma: no cover - compiled
    """The innovations (samples,) of the predictor ``zh' = lift zh + gain e``, ``e = cb^T
    (z - zh) + y0``, for ``z' = lift z + drive`` from ``z = zh = 0`` (:func:`whitening`:
    a constant fault's signature, before its normalisation)."""
    m = lift.shape[0]
    rho = np.empty(samples)
    z = np.zeros(m)
    zh = np.zeros(m)
    nz = np.empty(m)
    nzh = np.empty(m)
    for j in range(samples):
        e = 0.0
        for a in range(m):
            e += cb[a] * z[a]
        e += y0
        ch = 0.0
        for a in range(m):
            ch += cb[a] * zh[a]
        e -= ch
        rho[j] = e
        for a in range(m):
            t = 0.0
            tz = 0.0
            for c in range(m):
                t += lift[a, c] * zh[c]
                tz += lift[a, c] * z[c]
            nzh[a] = t + gain[a] * e
            nz[a] = tz + drive[a]
        zh[:] = nzh
        z[:] = nz
    return rho


DOUBLING_STEPS = 200   # most doubling steps of the Riccati equation
DOUBLING_TOL = 1e-12   # relative change of the solution at which the doubling stops
RICCATI_RESIDUAL = 1e-8   # largest relative residual of the equation a solution may leave
RICCATI_ITERATIONS = 20_000   # most steps of the plain recursion, the last resort


def riccati(f: np.ndarray, c: np.ndarray, q: np.ndarray, r: float,
            cross: np.ndarray) -> np.ndarray:
    """The one-step predictor's error covariance ``P`` (m, m) of ``z(s+1) = F z + w``,
    ``y = c^T z + v`` (``E ww^T = q``, ``E v^2 = r > 0``, ``E w v = cross``): the
    stabilising solution of the filter Riccati equation by the structure-preserving doubling
    algorithm (Chu, Fan, Lin and Wang 2004), which converges where the residual's zero at 1
    puts the pencil's eigenvalues next to the unit circle (quadratically off it); where it
    does not converge to a solution (residual over :data:`RICCATI_RESIDUAL`), by
    :func:`riccati_qz`."""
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
            if riccati_residual(f, c, q, r, cross, h) <= RICCATI_RESIDUAL:
                return h
            break   # converged to what does not solve the equation (ill-conditioned)
    return riccati_qz(f, c, q, r, cross)


def riccati_residual(f: np.ndarray, c: np.ndarray, q: np.ndarray, r: float,
                     cross: np.ndarray, p: np.ndarray) -> float:
    """The filter Riccati equation's residual at ``p``, relative to ``p``'s largest entry
    (:func:`riccati`'s arguments)."""
    k = f @ p @ c + cross
    res = f @ p @ f.T - np.outer(k, k) / (c @ p @ c + r) + q - p
    return float(np.abs(res).max() / max(np.abs(p).max(), 1e-300))


def riccati_qz(f: np.ndarray, c: np.ndarray, q: np.ndarray, r: float,
               cross: np.ndarray) -> np.ndarray:
    """:func:`riccati` by the generalised Schur (QZ) method, where the doubling does not
    converge or converges to what does not solve the equation (some block sums of a
    residual whose model has no noise of its own: the doubling's matrices stay near the
    unit circle); checked by the equation's residual. Where QZ fails too, the recursion
    itself (at most :data:`RICCATI_ITERATIONS` steps)."""
    from scipy.linalg import solve_discrete_are

    try:
        p = solve_discrete_are(f.T, c[:, None], q, np.array([[r]]), s=cross[:, None])
    except np.linalg.LinAlgError:   # the pencil too close to the unit circle for QZ
        p = np.full_like(q, np.nan)
    if riccati_residual(f, c, q, r, cross, p) <= RICCATI_RESIDUAL:
        return 0.5 * (p + p.T)
    p = q.copy()   # last: the Riccati recursion itself, from P = Q
    for _ in range(RICCATI_ITERATIONS):
        k = f @ p @ c + cross
        nxt = f @ p @ f.T - np.outer(k, k) / (c @ p @ c + r) + q
        nxt = 0.5 * (nxt + nxt.T)
        if np.abs(nxt - p).max() <= DOUBLING_TOL * np.abs(nxt).max():
            if riccati_residual(f, c, q, r, cross, nxt) <= RICCATI_RESIDUAL:
                return nxt
            break
        p = nxt
    raise ArithmeticError("the predictor's Riccati equation did not converge (doubling, "
                          "QZ and the recursion)")


def log_threshold(rate_per_hour: float, dt: float, tests: int, kind: str) -> float:
    """``log A``: each of a robot's ``tests`` tests has a mean time to a false alarm of at
    least ``A`` samples (of ``dt`` s each) when together they may raise ``rate_per_hour``;
    ``glr`` adds the log of its number of scales (module docstring)."""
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
                    rate_per_hour: float, dim: int, nu: float = 0.0, block: int = 1) -> dict:
    """One roster's :class:`~swarmftc.core.records.Detector` rows, full size ``m`` (the
    live robots at positions ``pos``; ``lap`` and ``variance`` (per axis, m^2) theirs;
    ``nu``: cusum's fault norm, m/s; ``block``: steps per sample, the tests run on sums of
    ``block`` residuals and ``lags`` count samples): ``deg`` (the roster's in-degrees),
    ``lift`` (m, m, m) [robot, row,
    column] (``F_k^block``), ``out`` (m, m, m) [observer, robot, state] (the block sum's
    output row), ``gain``, ``inv_std``, ``fit``, ``mode``, ``curv``, ``gate``, ``alpha``,
    ``beta``, ``limit`` and ``settle`` (samples, the slowest predictor's)."""
    ml = len(pos)
    deg = np.zeros(m)
    deg[pos] = np.diag(lap)
    lift = np.zeros((m, m, m))
    out = np.zeros((m, m, m))
    gain = np.zeros((m, m, m))
    inv = np.zeros((m, m))
    fit = np.zeros((m, m, 2))
    mode = np.zeros((m, m))
    settle = 0
    for k in range(ml):
        for i in range(ml):
            floor = max(FLOOR_REL * math.sqrt(max(variance[i, k], 0.0)), FLOOR_ABS)
            w = whitening(lap, ko, dt, std, k, i, floor=floor, block=block)
            lift[pos[k], pos[:, None], pos[None, :]] = w.lift
            out[pos[i], pos[k], pos] = w.output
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
    cut = log_threshold(rate_per_hour, dt * block, ml, kind)
    limit[pos] = cut
    with np.errstate(divide="ignore"):   # |D|^2 at which the simple bound reaches cut
        reach = 2.0 * cut * curv if kind == "glr" else ((cut + 0.5 * nu ** 2 * curv) / nu) ** 2
        gate = np.where(curv > 0, 1.0 / reach, 0.0)
    return {"deg": deg, "lift": lift, "out": out, "gain": gain, "inv_std": inv, "fit": fit,
            "mode": mode, "curv": curv, "gate": gate, "alpha": alpha, "beta": beta,
            "limit": limit, "settle": settle}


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
def graph_product(src, dst, k, track, deg, ptr, idx, dtko):  # pragma: no cover - compiled
    """``dst = F_k src = src - dt k_o (L src + e_k src_k)`` (m, n) on the roster ``track``
    (m,), through the graph (CSR ``ptr``, ``idx``; ``deg`` (m,) the roster's in-degrees;
    ``dtko = dt k_o``); rows off the roster are left as they are."""
    m, n = src.shape
    for i2 in range(m):
        if not track[i2]:
            continue
        c = deg[i2] + (1.0 if i2 == k else 0.0)
        for a in range(n):
            dst[i2, a] = c * src[i2, a]
        for jj in range(ptr[i2], ptr[i2 + 1]):
            j = idx[jj]
            if track[j]:
                for a in range(n):
                    dst[i2, a] -= src[j, a]
        for a in range(n):
            dst[i2, a] = src[i2, a] - dtko * dst[i2, a]


@njit(cache=True, inline="always")
def sequential_row(s, slot, col, own, nxt, track, fdi, plans, pid, team,
                   tmp):  # pragma: no cover - compiled
    """One observer's sequential tests at step ``s`` (module docstring); returns True if
    they decide this period (armed), with the statistics in ``fdi.seq_stat[slot]``.

    own, nxt (m, n) m: its estimate row before and after this period's update (the
    residual is ``(nxt - own) / (dt k_o)``, eq. 6); track (m,): its roster; fdi, plans: the
    records :class:`~swarmftc.core.records.Schedule` (its ``seq_*`` state) and
    :class:`~swarmftc.core.records.Plans` (its ``det_*`` constants); pid: its roster plan;
    team: the graph and gains; tmp (m, n): scratch.

    A sample is the sum of ``b = plans.det_block`` residuals (``fdi.seq_acc``), the block
    of steps ``b v' .. b v' + b - 1`` (the same blocks for every trial of a batch); at a
    block's last step its predictor (``F_k^b``, the block's output row and gain,
    :func:`whitening`) gives the sample's innovation, and the test takes it as sample
    ``u`` of its own count. In between, the statistics stay as they were (the largest of
    ``held``; ``-inf`` after a restart).

    The prefix sums ``P`` are kept by block: level 0 holds ``P`` after block ``v'`` at
    slot ``v' & mask``, level ``r`` at every ``2^r``-th block; a lag of stride ``2^r`` is
    tested at the blocks ``2^r`` divides (each trial of a batch at the same blocks,
    whatever its restarts). A test starts from a zeroed ring and its first sample (``u =
    0``) writes no ``P``, so the slot before its first ``w`` reads ``P(-1) = 0``; a lag
    needs ``L <= u``, and ``L / stride < RING`` keeps its old slot from being overwritten.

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
    power, mode, acc = fdi.seq_power[slot], plans.det_mode[pid, col], fdi.seq_acc[slot]
    stat, held = fdi.seq_stat[slot], fdi.seq_held[slot]
    armed = s >= fdi.seq_arm_at[slot]
    lift, out, deg = plans.det_lift[pid], plans.det_out[pid, col], plans.det_deg[pid]
    gain, inv = plans.det_gain[pid, col], plans.det_inv_std[pid, col]
    dtko = team.dt * team.ko
    inv_dtko = 1.0 / dtko
    limit = fdi.seq_limit[slot]
    fit, gate = plans.det_fit[pid, col], plans.det_gate[pid, col]
    lags, stride, groups = plans.det_lags, plans.det_stride, plans.det_groups
    energy = plans.det_energy[pid, col]
    block = plans.det_block
    ends = (s + 1) % block == 0   # this step ends a block: a sample
    bs = s // block               # the block's index
    m = track.shape[0]
    n = own.shape[1]
    levels = sums.shape[1]
    mask = sums.shape[2] - 1   # RING slots per level, a power of two
    for k in range(m):
        if not track[k]:
            stat[k] = -np.inf
            continue
        for a in range(n):
            acc[k, a] += nxt[k, a] - own[k, a]
        if ends:   # a sample: its innovation, the prefix sums and the lags due
            u = counts[k]     # samples of this test since it (re)started
            v = u - 1         # P(v), the prefix sum of samples 0..v, is at level 0's slot bs
            cur = bs & mask   # (slots by block, not by sample: the same for every trial of
            prev = (bs - 1) & mask   # a batch, restarted or not, which the SIMD lanes use)
            # the lags tested now: those whose stride (a power of two, nondecreasing)
            # divides bs, and that reach back no further than the first sample: a prefix
            top = 0
            while top < lags.shape[0] and lags[top] <= u and (bs & (stride[top] - 1)) == 0:
                top += 1
            zk = zh[k]
            x = power[k, 0] * mode[k] if u > 0 else 1.0   # the slow mode's regressor mode^u
            sxx = power[k, 1]
            # less the slow mode fitted to what came before: still white (u > 0)
            coef = x / sxx if u > 0 else 0.0
            norm = inv[k] / math.sqrt(1.0 + x * coef) if u > 0 else 0.0
            for a in range(n):   # the innovation (kept in acc until the update below)
                ch = 0.0         # the predicted sample
                for j in range(m):
                    ch += out[k, j] * zk[j, a]
                acc[k, a] = acc[k, a] * inv_dtko - ch
            nxt_zh = tmp   # F_k^b zh: a dense product, or block products through the graph
            if plans.det_sparse:
                for r in range(block):   # alternately into tmp and zk: the last is nxt_zh
                    src, nxt_zh = (zk, tmp) if r % 2 == 0 else (tmp, zk)
                    graph_product(src, nxt_zh, k, track, deg, team.ptr, team.idx, dtko)
            else:
                fk = lift[k]
                for i2 in range(m):   # (zero off the plan's roster)
                    for a in range(n):
                        tmp[i2, a] = 0.0
                    for j in range(m):
                        f = fk[i2, j]
                        for a in range(n):
                            tmp[i2, a] += f * zk[j, a]
            for a in range(n):
                e = acc[k, a]
                acc[k, a] = 0.0
                for i2 in range(m):
                    if track[i2]:
                        zk[i2, a] = nxt_zh[i2, a] + gain[k, i2] * e
                if not armed:
                    continue
                if u > 0:
                    w = (e - total[k, a] * coef) * norm
                    sums[k, 0, cur, 0, a] = sums[k, 0, prev, 0, a] + w   # P(-1) = 0
                    sums[k, 0, cur, 1, a] = sums[k, 0, prev, 1, a] + v * w
                    sums[k, 0, cur, 2, a] = sums[k, 0, prev, 2, a] + w * w
                total[k, a] += x * e
            if armed and u > 0:   # level r keeps P at every 2^r-th block: at (bs >> r) & mask
                r = 1
                while r < levels and (bs & ((1 << r) - 1)) == 0:
                    slot_r = (bs >> r) & mask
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
                while r < levels and (bs & ((1 << r) - 1)) == 0:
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
                        old = ((bs - lags[end - 1]) >> r) & mask   # (before the first
                        en = 0.0                                   # sample: P(-1) = 0)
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
                    old = ((bs - lag) >> r) & mask   # P(v - lag) at level r (bs - lag: a
                    dd = 0.0                         # multiple of 2^r, as lag and bs are)
                    for a in range(n):
                        da = lag_axis_term(sums[k, 0, cur, 0, a] - sums[k, r, old, 0, a],
                                           sums[k, 0, cur, 1, a] - sums[k, r, old, 1, a], p,
                                           q, start)
                        dd += da * da
                    val = cut * dd * gate[k, g]
                    if val >= cut:   # the simple bound reaches the threshold: the statistic
                        val = lag_log_ratio(plans, pid, col, k, g, dd, n)
                    if val > held[k, r]:
                        held[k, r] = val
                    g += 1
        if ends:   # each lag at its last test (-inf before any: not armed, restarted)
            best = -np.inf
            for r in range(levels):
                if held[k, r] > best:
                    best = held[k, r]
            stat[k] = best
        elif counts[k] == 0:   # held changes at a block's end, or at a restart (which
            stat[k] = -np.inf  # zeroes the count): otherwise the statistic stays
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
