"""Wire format of the estimate messages robots exchange (version 1).

A message is ``MAGIC`` (4 bytes ``b"SWF1"``), a little-endian ``uint32`` header length, a
UTF-8 JSON header, then the estimates as little-endian ``float64``, row-major
(``len(roster) x n``):

    header = {"v": 1, "team": "paper", "sender": 3, "seq": 1207, "step": 1206,
              "time": 12.06, "roster": [1, 2, 3, 4, 5],
              "excluded": [{"robot": 2, "step": 6616, "reason": "isolated"}],
              "drops": [{"robot": 4, "step": 7013}], "n": 2, "wall": 1765670400.123456}

``drops`` (optional) are the drops the sender has scheduled, each robot's step
(:mod:`swarmftc.core.agreement`). ``time`` is the scenario time of the step (s); ``wall``
(optional) the sender's wall clock at sending (s since the Unix epoch), from which
receivers measure message age.

``roster`` are the IDs the sender still tracks, in formation order; row ``r`` of the
estimates is its ``yh`` for ``roster[r]`` (m). A receiver always knows whose component is
whose. :class:`Inbox` drops, counts and logs every message that is malformed, has NaN or
infinite values, the wrong length, a foreign team, an unknown sender, or a sequence number
not newer than the last one taken from that sender (:func:`drop`); the robot carries on.
"""

from __future__ import annotations

import json
import logging
import math
import struct
from collections import Counter
from collections.abc import Iterable

import numpy as np

from ..robot import EstimateMessage

log = logging.getLogger(__name__)

WIRE_VERSION = 1
MAGIC = b"SWF1"
_LEN = struct.Struct("<I")
MAX_HEADER = 1 << 20


class WireError(ValueError):
    """A message that cannot be taken; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str):
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


REASONS = ("malformed", "version", "team", "unknown_sender", "wrong_length", "not_finite",
           "old_sequence", "bad_signature", "stale", "not_for_me")


def encode_estimate(msg: EstimateMessage, team: str, dt: float, signer=None,
                    wall: float | None = None, to=()) -> bytes:
    """Bytes of an estimate message (see module docstring), authenticated if ``signer`` is
    given (:mod:`swarmftc.runtime.auth`: a trailer of tags for the members ``to``, or an
    Ed25519 signature); ``wall``: the send time to stamp (s since the epoch)."""
    est = np.ascontiguousarray(msg.estimates, dtype="<f8")
    header = {"v": WIRE_VERSION, "team": team, "sender": int(msg.sender), "seq": int(msg.seq),
              "step": int(msg.step), "time": round(msg.step * dt, 12),
              "roster": [int(r) for r in msg.roster],
              "excluded": [{"robot": int(r), "step": int(s), "reason": str(why)}
                           for r, s, why in msg.excluded],
              "n": int(est.shape[1]) if est.ndim == 2 else 0}
    if msg.drops:
        header["drops"] = [{"robot": int(r), "step": int(s)} for r, s in msg.drops]
    if wall is not None:
        header["wall"] = float(wall)
    raw = json.dumps(header, separators=(",", ":")).encode()
    data = MAGIC + _LEN.pack(len(raw)) + raw + est.tobytes()
    return signer.sign(data, to) if signer is not None else data


def decode_estimate(data: bytes, team: str, dim: int, ids: Iterable[int],
                    verifier=None) -> EstimateMessage:
    """Parse and check one message; raises :class:`WireError` with the reason. With a
    ``verifier`` the message must carry the claimed sender's signature."""
    known = ids if isinstance(ids, (set, frozenset)) else set(ids)
    header, size = _header(data)
    if verifier is not None:  # tags and signatures trail the message: the header stands
        data = verifier.check(f"robot-{header.get('sender')}", data)
        if 8 + size > len(data):
            raise WireError("malformed", f"header length {size} does not fit {len(data)} bytes")
    try:
        version, sender, seq, step = (header["v"], header["sender"], header["seq"],
                                      header["step"])
        roster, n = header["roster"], header["n"]
        msg_team = header["team"]
    except (KeyError, TypeError) as exc:
        raise WireError("malformed", f"bad header ({exc})") from None
    if version != WIRE_VERSION:
        raise WireError("version", f"version {version!r}, this robot reads {WIRE_VERSION}")
    if msg_team != team:
        raise WireError("team", f"team {msg_team!r}, this robot is in {team!r}")
    ints = (sender, seq, step, n, *roster) if isinstance(roster, list) else (None,)
    if not all(type(v) is int for v in ints):
        raise WireError("malformed", "sender, seq, step, n and roster must be integers")
    if sender not in known or not known.issuperset(roster) or len(set(roster)) != len(roster):
        raise WireError("unknown_sender", f"sender {sender} or roster {roster} not in the team")
    body = len(data) - 8 - size
    if n != dim or body != 8 * dim * len(roster):
        raise WireError("wrong_length", f"{body} bytes for {len(roster)} x {dim} values "
                        f"(n = {n})")
    # a read-only view of the payload, no copy on a little-endian machine
    est = np.frombuffer(data, dtype="<f8", offset=8 + size).reshape(len(roster), dim)
    est = est.astype(float, copy=False)
    try:
        stamps = (float(header.get("time", 0.0)), float(header.get("wall", 0.0)))
    except (TypeError, ValueError):
        raise WireError("malformed", "time and wall must be numbers") from None
    if not np.isfinite(est).all() or not all(map(math.isfinite, stamps)):
        raise WireError("not_finite", "NaN or infinite values")
    try:
        excluded = tuple((int(e["robot"]), int(e["step"]), str(e["reason"]))
                         for e in header.get("excluded", []))
    except (KeyError, TypeError, ValueError):
        raise WireError("malformed", f"excluded {header.get('excluded')!r}") from None
    if not {r for r, _, _ in excluded} <= known:
        raise WireError("unknown_sender", f"excluded robots {excluded} not in the team")
    drops = header.get("drops", [])
    try:
        drops = tuple((e["robot"], e["step"]) for e in drops) if isinstance(drops, list) \
            else None
    except (KeyError, TypeError):
        drops = None
    if drops is None or not all(type(r) is int and type(s) is int and s >= 0
                                for r, s in drops):
        raise WireError("malformed", f"drops {header.get('drops')!r}")
    if not {r for r, _ in drops} <= known:
        raise WireError("unknown_sender", f"drops of robots {drops} not in the team")
    return EstimateMessage(sender, seq, step, tuple(roster), est, excluded,
                           float(header.get("wall", math.nan)), drops)


def _header(data: bytes) -> tuple[dict, int]:
    """The JSON header of a message and its length in bytes (``malformed`` if unreadable)."""
    if len(data) < 8 or data[:4] != MAGIC:
        raise WireError("malformed", "no SWF1 header")
    (size,) = _LEN.unpack_from(data, 4)
    if size > MAX_HEADER or 8 + size > len(data):
        raise WireError("malformed", f"header length {size} does not fit {len(data)} bytes")
    try:
        header = json.loads(data[8:8 + size].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WireError("malformed", f"bad header ({exc})") from None
    if not isinstance(header, dict):
        raise WireError("malformed", "the header is not a JSON object")
    return header, size


REPLAY_WINDOW = 64   # sequence numbers below a sender's newest that may still come late
LOGGED_FIRST = 10    # refused messages of one kind logged one by one, then every LOGGED_EVERY-th
LOGGED_EVERY = 1000


def drop(dropped, reason: str, what: str, exc: Exception) -> None:
    """Count a refused message under ``reason`` and log it: the first
    :data:`LOGGED_FIRST` of each reason, then every :data:`LOGGED_EVERY`-th with the count
    (a flood of forgeries must not fill the log)."""
    dropped[reason] += 1
    count = dropped[reason]
    if count <= LOGGED_FIRST:
        log.warning("dropped %s: %s", what, exc)
    elif count % LOGGED_EVERY == 0:
        log.warning("dropped %s: %s (%d refused as %s so far)", what, exc, count, reason)


class Inbox:
    """The latest valid message of each in-neighbour, with counts of what was dropped.

    :attr:`gaps` counts, per sender, the messages that never came (Zenoh drops a sample
    when a link's queue is full rather than stall the sender, and a best-effort link loses
    packets), so that no loss is silent.

    Replays are refused with a sliding window (as IPsec and DTLS do): a sequence number
    already taken, or ``REPLAY_WINDOW`` or more below the sender's newest, is *old*. A
    genuine message overtaken by a newer one (a replay of it can arrive first on another
    path) is still taken; refusing it would let a replaying outsider starve a robot of
    its neighbour's messages until it excluded it as silent (seen in the rogue test)."""

    def __init__(self, team: str, dim: int, ids: Iterable[int], senders: Iterable[int],
                 verifier=None):
        self.team, self.dim, self.verifier = team, dim, verifier
        self.ids = tuple(ids)
        self._known = frozenset(self.ids)
        self.senders = set(senders)
        self.latest: dict[int, EstimateMessage] = {}
        self._seen: dict[int, set[int]] = {}   # sequence numbers taken within the window
        self._span: dict[int, list[int]] = {}   # sender -> [lowest, highest, taken]
        self.dropped: Counter[str] = Counter()

    @property
    def gaps(self) -> dict[int, int]:
        """Per sender, the sequence numbers between its first and its newest message taken
        that never came: the messages the network lost."""
        return {j: hi - lo + 1 - taken for j, (lo, hi, taken) in self._span.items()}

    def offer(self, data: bytes) -> EstimateMessage | None:
        """Take a message if it is valid and new; otherwise count, log and drop it."""
        try:
            msg = decode_estimate(data, self.team, self.dim, self._known, self.verifier)
            if msg.sender not in self.senders:
                raise WireError("unknown_sender", f"{msg.sender} is not an in-neighbour")
            last = self.latest.get(msg.sender)
            seen = self._seen.setdefault(msg.sender, set())
            if last is not None and (msg.seq <= last.seq - REPLAY_WINDOW or msg.seq in seen):
                raise WireError("old_sequence", f"seq {msg.seq} after {last.seq} from "
                                f"{msg.sender}")
        except WireError as exc:
            drop(self.dropped, exc.reason, "message", exc)
            return None
        seen.add(msg.seq)
        span = self._span.setdefault(msg.sender, [msg.seq, msg.seq, 0])
        span[0], span[1], span[2] = min(span[0], msg.seq), max(span[1], msg.seq), span[2] + 1
        if last is None or msg.seq > last.seq:
            self.latest[msg.sender] = msg
            if len(seen) > 2 * REPLAY_WINDOW:
                floor = msg.seq - REPLAY_WINDOW
                self._seen[msg.sender] = {q for q in seen if q > floor}
        return msg
