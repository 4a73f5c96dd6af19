"""Adaptive thresholds ``mu[i, k](t)`` on the residual norms ``||r[i, k]||``.

Every mode gives ``mu[i, k](step) = steady[i, k] + decay[step, i, k]`` (``decay`` is zero past
its table), for the live robots of one roster. Three modes:

``"paper"``: eq. 22 exactly as published, with the noise bound ``eta_bar`` and the bound
``Y0 >= ||y~_k*(0)||`` as parameters and ``lambda = k_o min_k min Re eig(A_k)``:
``mu = beta + alpha exp(-lambda t)`` with
``beta = ((2 d_i + delta_ik) sqrt(N) k_o / lambda + delta_ik) eta_bar`` and
``alpha = (2 d_i + delta_ik)(Y0 - sqrt(N) k_o eta_bar / lambda)`` (eq. 32).

``"statistical"`` (default), derived from the noise model instead of a norm bound:
before any fault the residual is linear in the white measurement noise, so its stationary
per-axis variance ``S[i, k]`` follows exactly from the discrete Lyapunov equation of the
error dynamics (:func:`~swarmftc.core.errordynamics.residual_variance`) and
``||r[i, k]||^2 / S[i, k]`` is chi-square with ``n`` degrees of freedom. A robot tests its
``m`` residuals every step, ``3600 / dt`` steps an hour; to keep at most ``rate`` false
alarms per robot-hour the per-test probability is ``p = rate dt / (3600 m)`` (union bound),
and ``steady = sqrt(chi2.isf(p, n) S)``. Because the stationary covariance bounds the
covariance at every earlier time, the rate holds from t = 0. The decaying term covers the
initial estimation error exactly: every observer starts from the planned slots, so the
error about k is the same vector ``e_k`` for all of them with ``||e_k|| <= Y0 / sqrt(m)``,
and its part of the residual is ``W[s, i, k] e_k`` (``W`` from
:func:`~swarmftc.core.errordynamics.initial_response`); ``decay = |W[s, i, k]| Y0 / sqrt(m)``.

``"constant"``: one value for every residual, no decay (a baseline, and the only mode whose
design costs nothing for very large teams).

After a resize, which the whole team makes at one step (:mod:`~swarmftc.core.agreement`),
the stationary covariance of the old roster no longer bounds the residuals: the error
carries the old roster's covariance and initial error into the new dynamics. The variance
it carries over is exact up to 20 robots
(:func:`~swarmftc.core.errordynamics.transition_excess`) and bounded above
(:func:`~swarmftc.core.errordynamics.switch_excess_bound`), the initial error followed
through the switch (:func:`~swarmftc.core.errordynamics.switched_initial_response`), and
each observer holds the thresholds of the switch until it has died down
(:meth:`~swarmftc.design.TeamDesign.switch`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import special

from ..errors import DesignError
from . import errordynamics as ed
from .envelope import Decay

SECONDS_PER_HOUR = 3600.0


@dataclass(frozen=True)
class ThresholdSet:
    """Thresholds of one roster: ``steady`` (m, m) and the decaying term ``decay``
    (:class:`~swarmftc.core.envelope.Decay`, [step, i, k]), m."""

    steady: np.ndarray
    decay: Decay

    def at(self, step: int) -> np.ndarray:
        """Thresholds (m, m) at an integer step."""
        return self.steady + self.decay.at(step)

    def series(self, steps: np.ndarray) -> np.ndarray:
        """Thresholds (K, m, m) at integer steps (K,)."""
        return self.steady[None] + self.decay.series(steps)


@functools.lru_cache(maxsize=256)   # (scipy's chi2.isf: 0.15 ms a call, two a resize)
def chi_quantile(rate_per_hour: float, dt: float, m: int, dim: int) -> float:
    """Multiple ``q`` of the per-axis std: ``P(||r||^2 > q^2 S) = rate dt / (3600 m)``."""
    p = rate_per_hour * dt / (SECONDS_PER_HOUR * m)
    if not 0.0 < p < 1.0:
        raise DesignError(f"false-alarm rate {rate_per_hour}/robot-hour gives probability {p}")
    return float(np.sqrt(special.chdtri(dim, p)))   # chi2.isf (scipy.stats' own kernel)


def statistical(lap: np.ndarray, ko: float, dt: float, std: float, rate_per_hour: float,
                dim: int, y0: float, variance: np.ndarray | None = None,
                initial: np.ndarray | None = None,
                steady: np.ndarray | None = None) -> ThresholdSet:
    """Statistical thresholds (module docstring) for Laplacian ``lap`` (m, m); ``steady``:
    the steady part if already known (:func:`lossy_steady`)."""
    m = lap.shape[0]
    w = ed.initial_response(lap, ko, dt) if initial is None else initial
    if steady is None:
        var = ed.residual_variance(lap, ko, dt, std) if variance is None else variance
        steady = chi_quantile(rate_per_hour, dt, m, dim) * np.sqrt(var)
    if w.is_exact:
        w = Decay.exact(np.abs(w.table))
    return ThresholdSet(steady, w.scaled(y0 / np.sqrt(m)))   # a tail's W is nonnegative


MAX_ENUMERATED_LINKS = 12   # in-degree up to which lossy_steady sums over every heard set


def lossy_steady(lap: np.ndarray, loss: np.ndarray, moments: np.ndarray, std: float,
                 rate_per_hour: float, dt: float, dim: int) -> np.ndarray:
    """Steady thresholds (m, m) ``[i, k]`` of the statistical mode under i.i.d. message loss.

    Given the in-links heard at a step (set H, probability ``w_H``, independent of the
    error), ``r[i, k]`` is Gaussian per axis with variance ``V_H = a_H^T P_k a_H + std^2
    delta_ik`` (``a_H``: row i of ``A_k`` with only H heard; ``P_k`` from
    :func:`~swarmftc.core.errordynamics.lossy_moments`), so ``||r||^2`` is a mixture of
    scaled chi-squares and the threshold solves ``sum_H w_H P(chi2_n > mu^2 / V_H) = p``
    with the per-test probability ``p`` of :func:`chi_quantile`. Without loss it is the
    plain ``q sqrt(S)``. Above :data:`MAX_ENUMERATED_LINKS` in-links it takes one variance
    no heard set can exceed (the positive parts of every cross term).
    """
    from scipy.optimize import brentq  # (here only: importing scipy.optimize takes 0.3 s)

    m = lap.shape[0]
    p = rate_per_hour * dt / (SECONDS_PER_HOUR * m)
    q_chi = chi_quantile(rate_per_hour, dt, m, dim)
    eye = np.eye(m)
    out = np.empty((m, m))
    for i in range(m):
        nbrs = np.flatnonzero(lap[i] < 0)
        heard_p = 1.0 - loss[i, nbrs]
        diffs = eye[nbrs] - eye[i]                     # (d, m): e_j - e_i per in-link
        enumerate_sets = len(nbrs) <= MAX_ENUMERATED_LINKS
        if enumerate_sets:   # every heard set H, its probability and sum_{j in H} (e_j - e_i)
            sets = (np.arange(2 ** len(nbrs))[:, None] >> np.arange(len(nbrs))) & 1
            set_p = np.prod(np.where(sets == 1, heard_p, 1.0 - heard_p), axis=1)
            set_sums = sets.astype(float) @ diffs
        for k in range(m):
            pk = moments[k]
            base = -eye[i] if i == k else np.zeros(m)  # the measurement term, always there
            noise = std * std if i == k else 0.0
            if not enumerate_sets:
                cross = diffs @ pk @ diffs.T
                bound = (base @ pk @ base + np.maximum(2.0 * diffs @ pk @ base, 0.0).sum()
                         + np.maximum(cross, 0.0).sum() + noise)
                out[i, k] = q_chi * np.sqrt(bound)
                continue
            a = base + set_sums                        # (2^d, m)
            var = np.einsum("hm,mn,hn->h", a, pk, a) + noise
            keep = (set_p > 0) & (var > 0)
            weight, var = set_p[keep], var[keep]

            def excess(mu, weight=weight, var=var):
                return float(np.sum(weight * special.chdtrc(dim, mu * mu / var))) - p

            lo, hi = q_chi * np.sqrt(var.min()), q_chi * np.sqrt(var.max())
            out[i, k] = hi if hi - lo <= 1e-15 * hi else brentq(
                excess, lo, hi, xtol=1e-15, rtol=1e-12)
    return out


def paper_lambda(lap: np.ndarray, ko: float) -> float:
    """``lambda = k_o min_k min Re eig(A_k)`` (1/s): the decay rate of eq. 19, worst k."""
    return ko * ed.spectral_abscissa(lap)


def paper(lap: np.ndarray, ko: float, dt: float, eta_bar: float, y0: float,
          tol: float = 1e-9, lam: float | None = None,
          budget_bytes: int = ed.TABLE_BUDGET_BYTES) -> ThresholdSet:
    """Eq. 22 as published (module docstring); ``lam`` if already known. The decaying term
    is a table while it fits ``budget_bytes``, its closed form ``alpha e^(-lambda t)`` (a
    geometric tail from step 0) otherwise."""
    m = lap.shape[0]
    lam = paper_lambda(lap, ko) if lam is None else lam
    gain = 2.0 * np.diag(lap)[:, None] + np.eye(m)          # 2 d_i + delta_ik
    delta = np.eye(m)
    beta = (gain * np.sqrt(m) * ko / lam + delta) * eta_bar
    alpha = gain * (y0 - np.sqrt(m) * ko * eta_bar / lam)
    scale = max(float(np.max(np.abs(alpha))), 1e-300)
    n_steps = int(np.ceil(np.log(scale / (tol * float(beta.min()))) / (lam * dt))) + 1
    n_steps = max(n_steps, 1)
    if n_steps * 8 * m * m > budget_bytes:
        return ThresholdSet(beta, Decay(np.zeros((1, m, m)), alpha, math.exp(-lam * dt), 0,
                                        n_steps))
    t = np.arange(n_steps) * dt
    return ThresholdSet(beta, Decay.exact(alpha[None] * np.exp(-lam * t)[:, None, None]))


def constant(m: int, value: float) -> ThresholdSet:
    return ThresholdSet(np.full((m, m), float(value)), Decay.none(m))


def paper_eq36(m: int, ko: float, lam: float, eta_bar: float, y0: float,
               fault_norm: float) -> float:
    """``Delta_d_max`` (s) of eq. 36 (worst case d_i = 1, t_f = 0, i != l); NaN if no solution.

    ``alpha`` and ``beta`` are eq. 32's with ``d_i = 1, delta = 0``; ``gamma = min(k_o, lambda)``.
    """
    d = 1.0
    a = (2 * d) * y0 - (2 * d) * np.sqrt(m) * ko * eta_bar / lam
    b = (2 * d) * np.sqrt(m) * ko / lam * eta_bar
    sig = (m + d) / (ko * m) * fault_norm
    num, den = sig - 2.0 * b, 2.0 * a + sig
    if num <= 0 or den <= 0:
        return float("nan")
    return float(max(0.0, -np.log(num / den) / min(ko, lam)))


def paper_eq37(m: int, ko: float, lam: float, eta_bar: float, d: float = 1.0) -> float:
    """Smallest detectable fault ``||phi|| >= 2 k_o N beta / (N + d_i)`` (m/s), Remark 4.1."""
    beta = (2 * d) * np.sqrt(m) * ko / lam * eta_bar
    return float(2.0 * ko * m / (m + d) * beta)


def detection_delay_steps(thr: ThresholdSet, lap: np.ndarray, ko: float, dt: float,
                          fault_norm: float, start: int,
                          max_steps: int = ed.MAX_RESPONSE_STEPS,
                          robots: np.ndarray | None = None) -> np.ndarray:
    """Guaranteed isolation delay (steps) (m, m) ``[observer, robot]`` of a constant fault of
    size ``fault_norm`` (m/s) starting at step ``start``: the first delay at which the fault's
    part of ``||r[i, l]||`` exceeds twice the threshold (eq. 27's argument: the rest of the
    residual stays under one threshold); ``inf`` if none; columns ``robots`` only if given
    (:func:`~swarmftc.core.errordynamics.detection_delay`)."""
    return ed.detection_delay(lap, ko, dt, thr.steady, thr.decay, fault_norm, start, max_steps,
                              robots)


def min_detectable_fault(thr: ThresholdSet, ko: float) -> np.ndarray:
    """Smallest constant fault (m/s) that ``steady`` thresholds guarantee to isolate: ``2 k_o mu``.

    (m, m) as [observer, robot]; the steady signature is ``phi / k_o`` (MATH.md).
    """
    return 2.0 * ko * thr.steady


def expected_exceedances(thr: ThresholdSet, variance: np.ndarray, dt: float,
                         dim: int) -> np.ndarray:
    """Expected steps per hour (m,) that each robot sees a fault-free residual over its steady
    threshold, for Gaussian noise of per-axis variance ``variance`` (m, m): an upper bound
    on its false alarms per robot-hour.
    """
    p = special.chdtrc(dim, thr.steady**2 / variance)   # chi2.sf (scipy.stats' own kernel)
    return p.sum(axis=1) * SECONDS_PER_HOUR / dt
