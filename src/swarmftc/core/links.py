"""Lossy links: which estimate messages arrive, as a pure function of (seed, link, step).

A message that robot position ``sender`` sends after period ``step - 1`` (used by
``receiver`` in period ``step``) is lost with probability ``loss``, independently per link
and period. The draw is a SplitMix64 hash of ``(seed, sender, receiver, step)``, so every
backend (vectorised, nodes, lock-step processes) loses exactly the same messages for the
same seed, whatever order it visits links in, and no random stream is consumed.
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

_GOLDEN = uint64(0x9E3779B97F4A7C15)
_M1 = uint64(0xBF58476D1CE4E5B9)
_M2 = uint64(0x94D049BB133111EB)


@njit(cache=True, inline="always")
def _mix(z):  # pragma: no cover - compiled
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


@njit(cache=True, inline="always")
def delivered(seed, sender, receiver, step, loss):  # pragma: no cover - compiled
    """True if the message ``sender -> receiver`` used in period ``step`` arrives.

    seed, sender, receiver, step: non-negative integers (positions, not IDs); loss in
    [0, 1]: the probability that it is lost.
    """
    if loss <= 0.0:
        return True
    z = _mix(uint64(seed) * _GOLDEN + uint64(sender))
    z = _mix(z + uint64(receiver) * _GOLDEN)
    z = _mix(z + uint64(step) * _GOLDEN)
    u = np.float64(z >> uint64(11)) * (1.0 / 9007199254740992.0)
    return u >= loss
