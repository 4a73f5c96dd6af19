"""Fault models ``phi_i(t, u)`` as an affine effect on the applied input.

Robot ``i`` applies ``gain_i(t) * u_i + bias_i(t)`` instead of its command ``u_i``, so the
fault term of eq. 1 is ``phi_i = (gain_i - 1) u_i + bias_i``. On ``[start, end)``:

==========================  ==============  ==============================================
kind                        gain            bias (m/s)
==========================  ==============  ==============================================
``constant`` (eq. 38)       1               ``value``
``ramp``                    1               ``rate (t - start)``
``intermittent``            1               ``value`` while ``(t - start) mod period <
                                            duty period``, else 0
``stuck``                   0               ``value``
``loss_of_effectiveness``   ``1 - loss``    0
``runaway``                 1               ``value exp((t - start) / time_constant)``
                                            (exponent capped at 50)
``dead``                    0               0
==========================  ==============  ==============================================

Several faults on one robot combine: gains multiply, biases add.

A unicycle's wheel faults act on one wheel's speed the same affine way
(:func:`wheel_effect`): ``wheel_loss`` has gain ``1 - loss``, ``wheel_stuck`` gain 0 and
bias ``value`` (rad/s), applied after the wheel's command is clipped at its limit.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

RUNAWAY_EXPONENT_CAP = 50.0
WHEEL_FAULT_KINDS = ("wheel_loss", "wheel_stuck")  # act on a unicycle's wheels


def start_step(time: float, dt: float) -> int:
    """First step whose time ``step * dt`` is at or after ``time`` (s)."""
    return int(np.ceil(time / dt - 1e-9))


def fault_effect(
    faults: Sequence, positions: Sequence[int], steps: np.ndarray, dt: float, m: int,
    dim: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Gain (K, m) and bias (K, m, dim) of the applied input at integer ``steps`` (K,).

    ``positions[f]`` is the roster position of ``faults[f].robot``.
    """
    steps = np.asarray(steps, dtype=np.int64)
    gain = np.ones((len(steps), m))
    bias = np.zeros((len(steps), m, dim))
    for fault, p in zip(faults, positions):
        first = start_step(fault.start, dt)
        on = steps >= first
        if fault.end is not None:
            on &= steps < start_step(fault.end, dt)
        if not on.any():
            continue
        age = (steps[on] - first) * dt  # s since the fault started
        kind = fault.kind
        if kind in WHEEL_FAULT_KINDS:
            continue  # on the wheels: wheel_effect
        if kind in ("constant", "stuck"):
            bias[on, p] += np.asarray(fault.value, float)
        elif kind == "ramp":
            bias[on, p] += age[:, None] * np.asarray(fault.rate, float)
        elif kind == "intermittent":
            active = np.mod(age, fault.period) < fault.duty * fault.period - 1e-12
            idx = np.flatnonzero(on)[active]
            bias[idx, p] += np.asarray(fault.value, float)
        elif kind == "runaway":
            grow = np.exp(np.minimum(age / fault.time_constant, RUNAWAY_EXPONENT_CAP))
            bias[on, p] += grow[:, None] * np.asarray(fault.value, float)
        if kind in ("stuck", "dead"):
            gain[on, p] = 0.0
        elif kind == "loss_of_effectiveness":
            gain[on, p] *= 1.0 - fault.loss
    return gain, bias


WHEELS = {"left": 0, "right": 1}


def wheel_effect(faults: Sequence, positions: Sequence[int], steps: np.ndarray, dt: float,
                 m: int) -> tuple[np.ndarray, np.ndarray]:
    """Gain (K, m, 2) and bias (K, m, 2) rad/s of each unicycle's wheel speeds (left,
    right) at integer ``steps`` (K,): a wheel turns at ``gain * command + bias``."""
    steps = np.asarray(steps, dtype=np.int64)
    gain = np.ones((len(steps), m, 2))
    bias = np.zeros((len(steps), m, 2))
    for fault, p in zip(faults, positions):
        if fault.kind not in WHEEL_FAULT_KINDS:
            continue
        on = steps >= start_step(fault.start, dt)
        if fault.end is not None:
            on &= steps < start_step(fault.end, dt)
        w = WHEELS[fault.wheel]
        if fault.kind == "wheel_loss":
            gain[on, p, w] *= 1.0 - fault.loss
        else:
            gain[on, p, w] = 0.0
            bias[on, p, w] += fault.value
    return gain, bias


def has_wheel_faults(faults: Sequence) -> bool:
    """True if any of ``faults`` acts on a wheel."""
    return any(f.kind in WHEEL_FAULT_KINDS for f in faults)


def magnitude(fault) -> float:
    """Size ``||phi||`` (m/s) of a constant fault."""
    return float(np.linalg.norm(fault.value))
