"""Zenoh sessions and key expressions of the runtime (explicit endpoints, no multicast).

Keys under ``swarmftc/<team>/``: ``est/<id>`` (a robot's estimate message, wire format v1),
``meas/<id>`` (plant -> robot: its measurement), ``cmd/<id>`` (robot -> plant: its
command), ``ctl/ready/<id>`` and ``ctl/start`` / ``ctl/stop`` (start-up and shut-down).
"""

from __future__ import annotations

import json
import time


def open_session(listen: list[str], connect: list[str]):
    """A peer session listening on ``listen`` and connecting to ``connect`` endpoints
    (``tcp/127.0.0.1:7447``); multicast scouting is off, so nothing is discovered except
    what is named."""
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("peer"))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return zenoh.open(cfg)


def key(team: str, *parts) -> str:
    return "/".join(["swarmftc", team, *map(str, parts)])


def wait_for_peers(session, count: int, timeout: float) -> None:
    """Block until ``count`` peers are connected (then let declarations propagate)."""
    deadline = time.monotonic() + timeout
    while len(list(session.info.peers_zid())) < count:
        if time.monotonic() > deadline:
            raise TimeoutError(f"only {len(list(session.info.peers_zid()))} of {count} peers "
                               "connected")
        time.sleep(0.02)
    time.sleep(0.3)


def encode_json(obj) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


def sign_json(obj, signer, to=()) -> bytes:
    """A small JSON control message (measurement, command), authenticated for the members
    ``to`` if ``signer`` is given."""
    data = encode_json(obj)
    return signer.sign(data, to) if signer is not None else data


def open_json(data: bytes, verifier, name: str):
    """The object of a control message, checked against ``name``'s key if ``verifier``."""
    from .wire import WireError

    if verifier is not None:
        data = verifier.check(name, data)
    try:
        return json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WireError("malformed", str(exc)) from None
