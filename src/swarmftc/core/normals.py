"""Standard normal draws as a pure function of (seed, step, index): counter-based.

The draw for ``(seed, step, q)`` is a ziggurat sample (Marsaglia & Tsang 2000, 256 layers,
52-bit mantissas as in numpy) fed by a SplitMix64 hash of the three integers. There is
no stream: every backend, every chunking of the run and every layout of a batch (one
trial, trials by row, trials as SIMD lanes) reads the same numbers for the same seed.
The plant uses ``q = robot_position * dim + axis`` for measurement noise.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64

from .links import _GOLDEN, _mix

_SALT = uint64(0x6A09E667F3BCC909)  # keeps these hashes apart from the link-loss draws
_R = 3.6541528853610088  # start of the tail (the base strip's right edge)
_V = 0.00492867323399  # area of each of the 256 layers


def _tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ziggurat tables (Marsaglia & Tsang's ``zigset`` for 256 layers, 52-bit ints):
    ``ki`` acceptance bounds, ``wi`` widths per integer unit, ``fi`` densities at the
    layer edges."""
    m1 = 2.0**52
    ki = np.zeros(256, dtype=np.uint64)
    wi = np.zeros(256)
    fi = np.zeros(256)
    dn = tn = _R
    q = _V / math.exp(-0.5 * dn * dn)
    ki[0] = np.uint64(int(dn / q * m1))
    wi[0] = q / m1
    wi[255] = dn / m1
    fi[0] = 1.0
    fi[255] = math.exp(-0.5 * dn * dn)
    for i in range(254, 0, -1):
        dn = math.sqrt(-2.0 * math.log(_V / dn + math.exp(-0.5 * dn * dn)))
        ki[i + 1] = np.uint64(int(dn / tn * m1))
        tn = dn
        fi[i] = math.exp(-0.5 * dn * dn)
        wi[i] = dn / m1
    return ki, wi, fi


KI, WI, FI = _tables()  # read as compile-time constants by the kernels below
_MASK52 = uint64(0x000FFFFFFFFFFFFF)


@njit(cache=True)
def step_key(seed, step):  # pragma: no cover - compiled
    """Hash of (seed, step): the part of a draw's key shared by one step's draws."""
    return _mix(_mix(uint64(seed) * _GOLDEN ^ _SALT) + uint64(step) * _GOLDEN)


@njit(cache=True)
def _uniform(z):  # pragma: no cover - compiled
    """[0, 1) from the top 53 bits."""
    return np.float64(z >> uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def _rectangle(z):  # pragma: no cover - compiled
    """The fast path from the 64-bit word ``z``: layer (low 8 bits), sign, 52-bit
    abscissa; returns (x, whether x lies inside its layer's rectangle: 98.5 %)."""
    idx = np.int64(z & uint64(0xFF))
    r = z >> uint64(8)
    rabs = (r >> uint64(1)) & _MASK52
    x = np.float64(rabs) * WI[idx]
    x = -x if (r & uint64(1)) != uint64(0) else x
    return x, rabs < KI[idx]


@njit(cache=True)
def _slow_path(z):  # pragma: no cover - compiled
    """The draw from ``z`` when its rectangle rejects: wedge tests, tail and retries, each
    further 64-bit word from ``z`` advanced by the SplitMix increment."""
    idx = np.int64(z & uint64(0xFF))
    sign = ((z >> uint64(8)) & uint64(1)) != uint64(0)
    x, _ = _rectangle(z)
    t = uint64(0)
    while True:
        if idx == 0:  # tail beyond _R (Marsaglia's exponential method)
            while True:
                t += uint64(1)
                xx = -math.log1p(-_uniform(_mix(z + t * _GOLDEN))) / _R
                t += uint64(1)
                yy = -math.log1p(-_uniform(_mix(z + t * _GOLDEN)))
                if yy + yy > xx * xx:
                    return -(_R + xx) if sign else _R + xx
        t += uint64(1)
        if (FI[idx - 1] - FI[idx]) * _uniform(_mix(z + t * _GOLDEN)) + FI[idx] \
                < math.exp(-0.5 * x * x):
            return x
        t += uint64(1)  # rejected: a fresh draw
        r = _mix(z + t * _GOLDEN)
        x, inside = _rectangle(r)
        if inside:
            return x
        idx = np.int64(r & uint64(0xFF))
        sign = ((r >> uint64(8)) & uint64(1)) != uint64(0)


@njit(cache=True)
def normal(key, q):  # pragma: no cover - compiled
    """The standard normal draw ``q`` of the step whose :func:`step_key` is ``key``."""
    z = _mix(key + uint64(q) * _GOLDEN)
    x, inside = _rectangle(z)
    return x if inside else _slow_path(z)


@njit(cache=True)
def fill_normals(seed, first, scale, out):  # pragma: no cover - compiled
    """``out[j, c] = scale * N(seed, first + j, c)``; out (K, Q) C-contiguous."""
    for j in range(out.shape[0]):
        key = step_key(seed, first + j)
        for c in range(out.shape[1]):
            out[j, c] = scale * normal(key, c)


@njit(cache=True)
def fill_lane_normals(keys, scale, out, words, outside):  # pragma: no cover - compiled
    """``out[c, l] = scale * N(key l, c)`` for the step keys (L,) of L trials: the same
    draws as :func:`normal`, the fast path vectorised over lanes, the slow one after.
    out (Q, L) float64; words (L,) uint64 and outside (L,) bool scratch."""
    for c in range(out.shape[0]):
        rejected = False
        for l in range(keys.shape[0]):
            z = _mix(keys[l] + uint64(c) * _GOLDEN)
            x, inside = _rectangle(z)
            out[c, l] = x
            words[l] = z
            outside[l] = not inside
            rejected |= not inside
        if rejected:
            for l in range(keys.shape[0]):
                if outside[l]:
                    out[c, l] = _slow_path(words[l])
        for l in range(keys.shape[0]):
            out[c, l] = scale * out[c, l]


def normals(seed: int, first: int, count: int, size: int, scale: float = 1.0) -> np.ndarray:
    """Draws (count, size) for steps ``first .. first+count-1``, indices ``0 .. size-1``."""
    out = np.empty((count, size))
    fill_normals(seed, first, scale, out)
    return out
