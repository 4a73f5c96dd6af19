"""Fault models ``phi_i(t, u)`` as an affine effect on the applied input.

Robot ``i`` applies ``gain_i(t) * u_i + bias_i(t)`` instead of its command ``u_i``, so the
fault term of eq. 1 is ``phi_i = (gain_i - 1) u_i + bias_i``. A constant fault (eq. 38) is
``gain = 1, bias = value`` on ``[start, end)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .scenario import Fault


def start_step(time: float, dt: float) -> int:
    """First step whose time ``step * dt`` is at or after ``time`` (s)."""
    return int(np.ceil(time / dt - 1e-9))


def fault_effect(
    faults: Sequence[Fault], positions: Sequence[int], steps: np.ndarray, dt: float, m: int,
    dim: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Gain (K, m) and bias (K, m, dim) of the applied input at integer ``steps`` (K,).

    ``positions[f]`` is the roster position of ``faults[f].robot``.
    """
    steps = np.asarray(steps, dtype=np.int64)
    gain = np.ones((len(steps), m))
    bias = np.zeros((len(steps), m, dim))
    for fault, p in zip(faults, positions):
        on = steps >= start_step(fault.start, dt)
        if fault.end is not None:
            on &= steps < start_step(fault.end, dt)
        if fault.kind == "constant":
            bias[on, p] += np.asarray(fault.value, float)
    return gain, bias


def magnitude(fault: Fault) -> float:
    """Size ``||phi||`` (m/s) of a constant fault."""
    return float(np.linalg.norm(fault.value))
