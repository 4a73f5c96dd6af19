"""The control plane: the start-up handshake between the plant and the robots, with every
message authenticated like the estimates (:mod:`swarmftc.runtime.auth`).

- ``ready`` (robot -> plant, on ``ctl/ready/<id>``, repeated every 0.1 s until the start):
  ``{"v": 1, "kind": "ready", "team": ..., "sender": 3, "wall": ..., "nonce": "9f..."}``.
  ``nonce`` is 16 random bytes (hex) the robot draws once per process.
- ``start`` (plant -> every robot, on ``ctl/start``): ``{"v": 1, "kind": "start", "team":
  ..., "sender": "plant", "wall": ..., "t0": ..., "nonces": {"3": "9f...", ...}}``: the
  wall time of step 0 and the nonce of every robot's latest ``ready``.

A receiver takes a control message only if it carries its claimed sender's tag (with keys),
is of this team and kind, and is *fresh*: its ``wall`` stamp within :data:`WINDOW` s of the
receiver's clock and newer than the last one taken from that sender (a replay is refused).
A robot takes a ``start`` only if it carries its own nonce, so neither a forged start nor a
start replayed from an earlier run (whose nonces are old) can start it on a wrong clock;
the plant starts only the robots whose ``ready`` it has taken. Every refused message is
counted under ``control_<reason>`` (:data:`~swarmftc.runtime.wire.REASONS`, plus ``stale``
and ``not_for_me``) and the process carries on. The realtime clock already assumes clocks
synchronised to well under :data:`WINDOW` (NTP or PTP).
"""

from __future__ import annotations

import json
import math
import secrets
import time

from .wire import WireError, drop

CONTROL_VERSION = 1
WINDOW = 10.0   # s: how far a control message's wall stamp may be from the receiver's clock
KINDS = ("ready", "start")


def new_nonce() -> str:
    """A robot's start-up nonce (16 random bytes, hex)."""
    return secrets.token_hex(16)


def encode_control(kind: str, team: str, sender: int | str, body: dict, signer=None,
                   to=(), wall: float | None = None) -> bytes:
    """A control message (module docstring) of ``kind`` from ``sender`` (a robot ID, or
    ``"plant"``), authenticated for the members ``to`` if ``signer`` is given."""
    if kind not in KINDS:
        raise ValueError(f"kind {kind!r}: one of {KINDS}")
    msg = {"v": CONTROL_VERSION, "kind": kind, "team": team, "sender": sender,
           "wall": time.time() if wall is None else float(wall), **body}
    data = json.dumps(msg, separators=(",", ":")).encode()
    return signer.sign(data, to) if signer is not None else data


def decode_control(data: bytes, kind: str, team: str, sender: int | str, verifier=None,
                   now: float | None = None) -> dict:
    """The checked body of a control message of ``kind`` claimed by ``sender`` (the ID its
    key names, or ``"plant"``); raises :class:`~swarmftc.runtime.wire.WireError` with the
    reason (``stale``: its wall stamp is more than :data:`WINDOW` s from ``now``)."""
    if verifier is not None:
        name = "plant" if sender == "plant" else f"robot-{sender}"
        data = verifier.check(name, data)
    try:
        msg = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WireError("malformed", f"control message: {exc}") from None
    if not isinstance(msg, dict):
        raise WireError("malformed", "control message: not a JSON object")
    if msg.get("v") != CONTROL_VERSION:
        raise WireError("version", f"control version {msg.get('v')!r}, this process reads "
                        f"{CONTROL_VERSION}")
    if msg.get("team") != team:
        raise WireError("team", f"team {msg.get('team')!r}, this process is in {team!r}")
    if msg.get("kind") != kind or msg.get("sender") != sender:
        raise WireError("malformed", f"a {msg.get('kind')!r} from {msg.get('sender')!r} "
                        f"where a {kind!r} from {sender!r} was expected")
    wall = msg.get("wall")
    if type(wall) not in (int, float) or not math.isfinite(wall):
        raise WireError("malformed", f"control wall stamp {wall!r}: a finite number")
    now = time.time() if now is None else now
    if abs(wall - now) > WINDOW:
        raise WireError("stale", f"{kind} stamped {wall - now:+.1f} s from now "
                        f"(at most {WINDOW:g} s)")
    if kind == "ready":
        _nonce(msg.get("nonce"))
    else:
        t0, nonces = msg.get("t0"), msg.get("nonces")
        if type(t0) not in (int, float) or not math.isfinite(t0) or t0 - now > WINDOW:
            # a start re-sent during the run has a t0 in the past; none is far ahead
            raise WireError("malformed", f"start t0 {t0!r}: a wall time at most {WINDOW:g} "
                            "s ahead")
        if not isinstance(nonces, dict):
            raise WireError("malformed", f"start nonces {nonces!r}: an object")
        for v in nonces.values():
            _nonce(v)
    return msg


def _nonce(value) -> None:
    if type(value) is not str or len(value) != 32 or not all(c in "0123456789abcdef"
                                                             for c in value):
        raise WireError("malformed", f"nonce {value!r}: 32 hex digits")


class ControlGate:
    """Control messages of one kind, taken fresh and in order per sender, with counts of
    what was refused (``dropped``, a Counter shared with the process's other counts)."""

    def __init__(self, kind: str, team: str, verifier, dropped):
        self.kind, self.team, self.verifier, self.dropped = kind, team, verifier, dropped
        self.last: dict = {}   # sender -> newest wall stamp taken

    def offer(self, data: bytes, sender: int | str, now: float | None = None) -> dict | None:
        """The message if it is valid, fresh and newer than the last from ``sender``."""
        try:
            msg = decode_control(data, self.kind, self.team, sender, self.verifier, now)
            if msg["wall"] <= self.last.get(sender, -math.inf):
                raise WireError("old_sequence", f"{self.kind} from {sender} stamped "
                                f"{msg['wall']} after {self.last[sender]}")
        except WireError as exc:
            drop(self.dropped, f"control_{exc.reason}", f"{self.kind} message", exc)
            return None
        self.last[sender] = msg["wall"]
        return msg
