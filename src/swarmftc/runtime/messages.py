"""The plant's and the robots' JSON messages: measurements (plant -> robot, on
``meas/<id>``) and commands (robot -> plant, on ``cmd/<id>``), authenticated for their one
recipient like the estimates (:mod:`swarmftc.runtime.auth`).

- measurement: ``{"step": 120, "pos": [x, y], "wall": ..., "near": [[id, px, py, vx, vy],
  ...]}`` (``near``, with ``[safety]`` only: the robot's proximity reading, every robot's
  position and velocity over the last period);
- command: ``{"step": 120, "sender": 3, "u": [ux, uy]}``.

Each decoder returns the checked values or raises
:class:`~swarmftc.runtime.wire.WireError` with its reason; the processes count and drop
what is refused.
"""

from __future__ import annotations

import math

import numpy as np

from .transport import finite_vector, open_json
from .wire import WireError


def decode_measurement(data: bytes, dim: int, ids, verifier=None):
    """``(step, position (dim,) m, wall sent s or NaN, near or None)`` of a measurement;
    ``near``: the proximity reading by known robot ID, (2, dim) each."""
    d = open_json(data, verifier, "plant")
    if not isinstance(d, dict):
        raise WireError("malformed", f"measurement {d!r}: an object")
    try:
        step, pos = _step(d["step"]), finite_vector(d["pos"], dim, "measurement")
    except KeyError as exc:
        raise WireError("malformed", f"measurement without {exc}") from None
    sent = d.get("wall", math.nan)
    if type(sent) not in (int, float):
        raise WireError("malformed", f"measurement wall {sent!r}: a number")
    near = decode_near(d["near"], dim, ids) if "near" in d else None
    return step, pos, float(sent), near


def decode_near(rows, dim: int, ids) -> dict[int, np.ndarray]:
    """A proximity reading, rows [ID, position (n), velocity (n)], by known robot ID."""
    known = ids if isinstance(ids, (set, frozenset)) else set(ids)
    out = {}
    if type(rows) is not list:
        raise WireError("malformed", f"proximity reading {rows!r}: a list of rows")
    for row in rows:
        if type(row) is not list or not row or type(row[0]) is not int or row[0] not in known:
            raise WireError("malformed", f"proximity row {row!r}: a known robot ID first")
        out[row[0]] = finite_vector(row[1:], 2 * dim, "proximity").reshape(2, dim)
    return out


def decode_command(data: bytes, claimed: int, dim: int, verifier=None) -> tuple[int, np.ndarray]:
    """``(step, u (dim,) m/s)`` of a command that came on robot ``claimed``'s key."""
    msg = open_json(data, verifier, f"robot-{claimed}")
    if not isinstance(msg, dict):
        raise WireError("malformed", f"command {msg!r}: an object")
    try:
        if msg["sender"] != claimed:
            raise WireError("malformed", f"command {msg!r} on the key of {claimed}")
        return _step(msg["step"]), finite_vector(msg["u"], dim, "command")
    except KeyError as exc:
        raise WireError("malformed", f"command without {exc}") from None


def _step(value) -> int:
    if type(value) is not int or value < 0:
        raise WireError("malformed", f"step {value!r}: an integer >= 0")
    return value


def claimed_id(key_expr: str) -> int:
    """The robot ID a message's key ends with (``.../cmd/3``); ``malformed`` otherwise."""
    tail = key_expr.rsplit("/", 1)[-1]
    if not tail.isdigit():
        raise WireError("malformed", f"key {key_expr!r}: no robot ID")
    return int(tail)
