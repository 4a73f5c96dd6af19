"""Which swept keys a sweep's figures put on the x axis and as separate series.

One swept key: its values on x. Two: the one with more values on x (numeric first), a
series per value of the other. More: the two whose values change the results most (the
spread of the per-value mean detection probability and median delay), the others listed in
the point tables.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

#: units of swept keys, by pattern (the scenario reference in the README)
UNITS = (
    (r"faults\[\d+\]\.(start|end|period|time_constant)$", "s"),
    (r"faults\[\d+\]\.value(\[\d+\])?$", "m/s"),
    (r"faults\[\d+\]\.rate(\[\d+\])?$", "m/s^2"),
    (r"faults\[\d+\]\.(loss|duty)$", "fraction"),
    (r"^noise\.std$", "m"),
    (r"^gains\.(observer|control)$", "1/s"),
    (r"^sim\.(dt|duration)$", "s"),
    (r"^links\.loss$", "probability per message"),
    (r"^fdi\.false_alarm_rate$", "per robot-hour"),
    (r"^fdi\.(max_detection_delay|grace)$", "s"),
    (r"^fdi\.model_error$", "m/s"),
    (r"^initial\.spread$", "m"),
    (r"^mission\.formation\.radius$", "m"),
    (r"^safety\.min_distance$", "m"),
)


def axis_label(key: str | None) -> str:
    """``key`` with its unit, for an axis: ``"noise.std (m)"``; None: ``"sweep point"``."""
    if key is None:
        return "sweep point"
    for pattern, unit in UNITS:
        if re.search(pattern, key):
            return f"{key} ({unit})"
    return key


@dataclass(frozen=True)
class SweepLayout:
    """``x``: the key on the x axis (None: the point index); ``series``: the key with one
    line per value (or None); ``rest``: the other swept keys."""

    keys: tuple[str, ...]
    x: str | None
    series: str | None
    rest: tuple[str, ...]


def swept_keys(points: list[dict]) -> list[str]:
    """The override keys of a sweep's points, in their first-seen order."""
    keys: list[str] = []
    for p in points:
        for k in p["overrides"]:
            if k not in keys:
                keys.append(k)
    return keys


def numeric(value: Any) -> float | None:
    """``value`` as a float if it is a number (not a bool), else None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return float(value)
    return None


def x_number(value: Any) -> float | None:
    """A swept value as a position on a numeric axis: a number itself, a vector of equal
    numbers (a fault ``[0.05, 0.05]``) its component, another vector of numbers its norm;
    None for anything else (a mode name)."""
    n = numeric(value)
    if n is not None:
        return n
    if isinstance(value, (list, tuple)) and value and all(numeric(v) is not None
                                                            for v in value):
        comps = [float(v) for v in value]
        return comps[0] if all(c == comps[0] for c in comps) else float(np.linalg.norm(comps))
    return None


def x_label(points: list[dict], key: str | None) -> str:
    """The axis label of ``key``: :func:`axis_label`, plus "per axis" or "norm" where its
    values are vectors."""
    label = axis_label(key)
    if key is None:
        return label
    vals = [p["overrides"].get(key) for p in points]
    if vals and all(isinstance(v, (list, tuple)) for v in vals):
        equal = all(len(set(map(float, v))) == 1 for v in vals if v)
        return label + (", per axis" if equal else ", norm")
    return label


def _values(points: list[dict], key: str) -> list[Any]:
    out = []
    for p in points:
        v = p["overrides"].get(key)
        if v not in out:
            out.append(v)
    return out


def _effect(points: list[dict], key: str) -> float:
    """How much the results move with ``key``: the largest spread, over the values of
    ``key``, of the mean detection probability and of the mean median delay relative to
    its mean."""
    spreads = []
    for metric in ("detection_probability", "delay_median"):
        groups = {}
        for p in points:
            v = p.get(metric) if metric != "delay_median" else (p.get("delay_max") or {}).get(
                "median")
            if v is None or not np.isfinite(v):
                continue
            groups.setdefault(repr(p["overrides"].get(key)), []).append(float(v))
        means = [float(np.mean(g)) for g in groups.values()]
        if len(means) >= 2:
            scale = 1.0 if metric == "detection_probability" else max(np.mean(means), 1e-12)
            spreads.append((max(means) - min(means)) / scale)
    return max(spreads, default=0.0)


def sweep_layout(points: list[dict]) -> SweepLayout:
    """The layout of a sweep's figures (module docstring)."""
    keys = swept_keys(points)
    if not keys:
        return SweepLayout((), None, None, ())

    def rank(k: str) -> tuple:
        vals = _values(points, k)
        is_num = all(x_number(v) is not None for v in vals)
        return (is_num, len(vals))

    if len(keys) == 1:
        return SweepLayout(tuple(keys), keys[0], None, ())
    if len(keys) == 2:
        x, s = sorted(keys, key=rank, reverse=True)
        return SweepLayout(tuple(keys), x, s, ())
    top = sorted(keys, key=lambda k: (_effect(points, k), rank(k)), reverse=True)[:2]
    x, s = sorted(top, key=rank, reverse=True)
    return SweepLayout(tuple(keys), x, s, tuple(k for k in keys if k not in (x, s)))


__all__ = ["UNITS", "SweepLayout", "axis_label", "numeric", "sweep_layout", "swept_keys",
           "x_label", "x_number"]
