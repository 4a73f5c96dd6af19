"""Zenoh sessions and key expressions of the runtime (explicit endpoints, no multicast).

Keys under ``swarmftc/<team>/``: ``est/<id>`` (a robot's estimate message, wire format v1),
``meas/<id>`` (plant -> robot: its measurement), ``cmd/<id>`` (robot -> plant: its
command; both :mod:`swarmftc.runtime.messages`), ``ctl/ready/<id>`` and ``ctl/start``
(start-up: :mod:`swarmftc.runtime.control`).
"""

from __future__ import annotations

import json
import math
import re
import threading
import time
from collections.abc import Callable
from functools import cache

import numpy as np

MODES = ("peer", "client", "router")
ROUTER_WAIT = 30.0   # s a client keeps trying its routers (one started after it, restarting)
RING = 64   # samples a polled subscription keeps (the newest; older ones are dropped)


@cache
def _zenoh():
    """The ``zenoh`` module, or :class:`~swarmftc.errors.MissingExtra` naming the
    ``runtime`` extra."""
    from ..extras import import_from

    return import_from("runtime", "zenoh", "the Zenoh transport (swarmftc.runtime)")


def open_session(listen: list[str], connect: list[str], mode: str = "peer"):
    """A Zenoh session listening on ``listen`` and connecting to ``connect`` endpoints
    (``tcp/127.0.0.1:7447``); multicast scouting is off, so nothing is discovered except
    what is named. ``mode``: ``"peer"`` (the full mesh), ``"client"`` (everything through
    the routers it connects to) or ``"router"`` (:func:`run_router`). A client waits up to
    :data:`ROUTER_WAIT` s for one of its routers (Zenoh retries meanwhile), so that the
    processes of a team need not start after their router; then it gives up
    (:class:`~swarmftc.errors.GaveUp`, naming the endpoints)."""
    zenoh = _zenoh()

    if mode not in MODES:
        raise ValueError(f"mode {mode!r}: one of {MODES}")
    check_endpoints(listen, connect)
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if mode != "client":
        try:
            return zenoh.open(cfg)
        except zenoh.ZError as exc:
            raise _unopened(listen, connect, exc) from None
    cfg.insert_json5("connect/timeout_ms", str(round(ROUTER_WAIT * 1000)))
    try:
        return zenoh.open(cfg)
    except zenoh.ZError:
        from ..errors import GaveUp

        raise GaveUp(f"no Zenoh router answered at {', '.join(connect) or '(no --connect)'} "
                     f"within {ROUTER_WAIT:g} s: start `swarmftc router --listen ENDPOINT` "
                     "there, or give its endpoint with --connect") from None


ENDPOINT_VALID = ("a Zenoh endpoint <protocol>/<address>[?<metadata>], e.g. "
                  "tcp/127.0.0.1:7447 or tcp/0.0.0.0:7447")


def _reason(exc: Exception) -> str:
    """A Zenoh error's message without its Rust source locations."""
    text = str(exc)
    found = re.search(r'msg: "([^"]*)"', text)
    text = found.group(1) if found else text
    text = re.sub(r"\s+at /\S+:\d+\.?\]?", "", text).replace(": [", ": ")
    return text.strip().rstrip(":")


def check_endpoints(listen: list[str], connect: list[str]) -> None:
    """Refuse (:class:`~swarmftc.errors.ScenarioError` on ``--listen`` or ``--connect``)
    an endpoint that Zenoh cannot parse, before a process compiles or waits for peers."""
    zenoh = _zenoh()
    from ..errors import ScenarioError

    for option, endpoints in (("--listen", listen), ("--connect", connect)):
        for endpoint in endpoints:
            try:
                zenoh.Config().insert_json5("listen/endpoints", json.dumps([endpoint]))
            except zenoh.ZError as exc:
                raise ScenarioError("<command line>", option, endpoint, ENDPOINT_VALID,
                                    _reason(exc)) from None


def _unopened(listen: list[str], connect: list[str], exc: Exception):
    """The error for a session Zenoh would not open: the endpoint its message names (a
    port in use, an unknown protocol or host), else every endpoint given."""
    from ..errors import ScenarioError

    reason = _reason(exc)
    for option, endpoints in (("--listen", listen), ("--connect", connect)):
        for endpoint in endpoints:
            if endpoint in str(exc) or endpoint.split("/", 1)[-1] in str(exc):
                return ScenarioError("<command line>", option, endpoint,
                                     f"{ENDPOINT_VALID}, free and reachable here", reason)
    return ScenarioError("<command line>", "--listen/--connect", [*listen, *connect],
                         f"{ENDPOINT_VALID}, free and reachable here", reason)


@cache
def stamped():
    """What a publisher passes as ``timestamp_instrumentation``: Zenoh then records, in the
    receiving session's own thread, when each sample arrived (:func:`arrival_time`)."""
    zenoh = _zenoh()

    return zenoh.TimestampInstrumentationBuilder().set_receive(True).build()


def arrival_time(sample) -> float:
    """When ``sample`` reached this session (s since the epoch): Zenoh's receive record if
    the publisher asked for one (:func:`stamped`), else now."""
    zenoh = _zenoh()

    stack = sample.timestamp_stack
    if stack is not None:
        for record in stack.records:
            if record.point == zenoh.InterceptionPoint.RECEIVE and not record.is_custom:
                return record.timestamp().get_time_as_ntp64().as_secs_f64()
    return time.time()


def sample_key(sample) -> str:
    """The key expression a sample came on (for :class:`Arrivals`' ``meta``)."""
    return str(sample.key_expr)


class Arrivals:
    """Samples that have arrived, kept as ``(kind, meta(sample), payload bytes)`` until the
    owner's loop takes them (:meth:`take`, with ``cond`` held).

    ``polled=False`` (lock-step rounds, paced by arrivals): a callback on Zenoh's receiving
    thread queues each sample and wakes the loop through ``cond``. ``polled=True``
    (realtime loops, on their own clock): each subscription is a Zenoh channel that
    :meth:`take` drains, so no Python runs on Zenoh's threads."""

    def __init__(self, polled: bool):
        self.polled = polled
        self.cond = threading.Condition()
        self._queued: list[tuple[str, object, bytes]] = []
        self._channels: list[tuple[str, Callable, object]] = []   # (kind, meta, subscriber)

    def subscribe(self, session, key_expr: str, kind: str, meta: Callable = sample_key,
                  fifo: int = 0):
        """Subscribe to ``key_expr``, whose samples are tagged ``kind``. Polled, the
        channel keeps the newest ``RING`` samples, or with ``fifo`` > 0 up to that many in
        order (Zenoh then waits rather than drop one)."""
        zenoh = _zenoh()

        if self.polled:
            channel = (zenoh.handlers.FifoChannel(fifo) if fifo
                       else zenoh.handlers.RingChannel(RING))
            sub = session.declare_subscriber(key_expr, channel)
            self._channels.append((kind, meta, sub))
            return sub
        queued, cond = self._queued, self.cond

        def on_sample(sample) -> None:
            item = (kind, meta(sample), sample.payload.to_bytes())
            with cond:
                queued.append(item)
                cond.notify_all()

        return session.declare_subscriber(key_expr, zenoh.handlers.Callback(on_sample,
                                                                            indirect=False))

    def take(self) -> list[tuple[str, object, bytes]]:
        """Everything that has arrived since the last call, in order per subscription."""
        for kind, meta, sub in self._channels:
            while (sample := sub.try_recv()) is not None:
                self._queued.append((kind, meta(sample), sample.payload.to_bytes()))
        items, self._queued[:] = self._queued[:], []
        return items


def publisher(session, key_expr: str):
    """A publisher of the team's data (estimates, measurements, commands), congestion
    control ``DROP`` (Zenoh's default for publications, named here as a choice): a link
    whose queue is full (its receiver stalled for long) loses samples instead of stalling
    the sender, since one stopped robot must not stop its in-neighbours; receivers count
    what is lost by the sequence numbers (:attr:`~swarmftc.runtime.wire.Inbox.gaps`), and
    the plant's measurements acknowledge commands, which robots send again when they are
    not (:mod:`~swarmftc.runtime.checkpoint`). Priority and batching stay Zenoh's
    defaults: ``REAL_TIME`` with ``express`` measured no faster on loopback, and that
    priority's queue holds one batch, so a burst (the lock-step plant's measurements,
    through a router) had samples dropped and a robot gave up waiting for one."""
    zenoh = _zenoh()

    return session.declare_publisher(key_expr, congestion_control=zenoh.CongestionControl.DROP)


def key(team: str, *parts) -> str:
    return "/".join(["swarmftc", team, *map(str, parts)])


def wait_for_peers(session, count: int, timeout: float, mode: str = "peer") -> None:
    """Block until ``count`` peers (a client: routers) are connected, then let
    declarations propagate."""
    deadline = time.monotonic() + timeout
    seen = session.info.routers_zid if mode == "client" else session.info.peers_zid
    what = "routers" if mode == "client" else "peers"
    while len(list(seen())) < count:
        if time.monotonic() > deadline:
            raise TimeoutError(f"only {len(list(seen()))} of {count} {what} connected")
        time.sleep(0.02)
    time.sleep(0.3)


def run_router(listen: list[str], connect: list[str] = (), stop=None) -> None:
    """A Zenoh router on ``listen`` (optionally linked to other routers) until SIGTERM or
    SIGINT, or until ``stop`` (a ``threading.Event``) is set. It routes in Zenoh's own
    threads: no message reaches Python."""
    import signal
    import threading

    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())
    session = open_session(listen, list(connect), mode="router")
    try:
        while not stop.wait(0.5):
            pass
    finally:
        session.close()


def encode_json(obj) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


def sign_json(obj, signer, to=()) -> bytes:
    """A small JSON control message (measurement, command), authenticated for the members
    ``to`` if ``signer`` is given."""
    data = encode_json(obj)
    return signer.sign(data, to) if signer is not None else data


def finite_vector(value, n: int, what: str) -> np.ndarray:
    """``value`` as an (n,) float array if it is a list of n finite numbers; else raises
    ``WireError("malformed")`` naming ``what`` (checked in Python: for a few numbers that
    is several times faster than numpy's reductions)."""
    from .wire import WireError

    if (type(value) is not list or len(value) != n
            or not all(type(v) in (float, int) and math.isfinite(v) for v in value)):
        raise WireError("malformed", f"{what} {value!r}: {n} finite numbers expected")
    return np.array(value, dtype=float)


def open_json(data: bytes, verifier, name: str):
    """The object of a control message, checked against ``name``'s key if ``verifier``."""
    from .wire import WireError

    if verifier is not None:
        data = verifier.check(name, data)
    try:
        return json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WireError("malformed", str(exc)) from None
