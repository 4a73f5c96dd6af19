"""The single integrator of the paper (eq. 1): ``x' = u + phi``, explicit Euler per period."""

from __future__ import annotations

import numpy as np
from numba import njit

from .base import Plant


@njit(cache=True, inline="always")
def integrate(x, u, gain, bias, dt):  # pragma: no cover - compiled
    """One period of eq. 1: ``x += dt * (gain u + bias)``; x, u, bias (m, n), gain (m,).

    The one implementation of the single integrator: the compiled loops call it inline and
    :class:`SingleIntegrator` from Python (the SIMD lanes write it once more, lane last)."""
    m, n = x.shape
    for i in range(m):
        for a in range(n):
            x[i, a] += dt * (gain[i] * u[i, a] + bias[i, a])


class SingleIntegrator(Plant):
    """Robots that are ideal points (the paper's model), B trials: state ``x`` (B, m, n) m."""

    compiled = True
    STATE = ("x",)
    inline_model = 0   # plants.inline.SINGLE_INTEGRATOR

    def __init__(self, design, x0: np.ndarray, seeds=None):
        super().__init__(design, x0, seeds)
        self.x = np.array(x0, dtype=float)

    @property
    def positions(self) -> np.ndarray:
        return self.x

    def step(self, u: np.ndarray, gain: np.ndarray, bias: np.ndarray,
             active: np.ndarray | None = None) -> None:
        for b in range(len(self.x)):
            if active is None:
                integrate(self.x[b], u[b], gain[b], bias[b], self.dt)
                continue
            for p in np.flatnonzero(active[b]):
                q = slice(p, p + 1)
                integrate(self.x[b, q], u[b, q], gain[b, q], bias[b, q], self.dt)
