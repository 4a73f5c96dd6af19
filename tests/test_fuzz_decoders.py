"""Fuzzing every decoder a process runs on what arrives (estimates, measurements, commands,
control messages): random bytes, mutated genuine messages and random JSON documents. Each
input is either taken, with checked values, or refused with a WireError; nothing else
escapes (no crash of a process, whatever the network carries)."""

from __future__ import annotations

import json
import math
import time
from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmftc.robot import EstimateMessage
from swarmftc.runtime.auth import generate_team_keys, load_credentials
from swarmftc.runtime.control import ControlGate, decode_control, encode_control, new_nonce
from swarmftc.runtime.messages import claimed_id, decode_command, decode_measurement
from swarmftc.runtime.wire import Inbox, WireError, decode_estimate, encode_estimate

IDS = (1, 2, 3, 4, 5)
FUZZ = settings(max_examples=300, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def creds(tmp_path_factory):
    keys = tmp_path_factory.mktemp("keys")
    generate_team_keys(IDS, keys, "hmac")
    return {name: load_credentials(keys, name) for name in
            ("plant", *(f"robot-{i}" for i in IDS))}


def _genuine(creds) -> dict[str, bytes]:
    """One genuine message of each kind, authenticated for its recipient."""
    est = EstimateMessage(3, 10, 9, (1, 3, 4, 5), np.arange(8.0).reshape(4, 2),
                          ((2, 600, "isolated"),))
    meas = {"step": 4, "pos": [0.5, 1.0], "wall": time.time(),
            "near": [[1, 0.0, 0.0, 0.1, 0.0], [3, 1.0, 1.0, 0.0, 0.0]]}
    cmd = {"step": 7, "sender": 3, "u": [0.1, -0.2]}
    plant, robot3 = creds["plant"][0], creds["robot-3"][0]
    return {
        "est": encode_estimate(est, "t", 0.01, signer=robot3, to=["robot-4"]),
        "meas": plant.sign(json.dumps(meas).encode(), ["robot-4"]),
        "cmd": robot3.sign(json.dumps(cmd).encode(), ["plant"]),
        "ready": encode_control("ready", "t", 3, {"nonce": new_nonce()}, robot3, ["plant"]),
        "start": encode_control("start", "t", "plant", {"t0": time.time() + 1,
                                                        "nonces": {"4": new_nonce()}},
                                plant, ["robot-4"]),
    }


def _decoders(creds):
    """Every decoder, as (name, function of bytes), with and without keys."""
    at4, at_plant = creds["robot-4"][1], creds["plant"][1]
    out = []
    for keyed, v4, vp in ((True, at4, at_plant), (False, None, None)):
        out += [
            (f"estimate{keyed}", lambda d, v=v4: decode_estimate(d, "t", 2, IDS, v)),
            (f"measurement{keyed}", lambda d, v=v4: decode_measurement(d, 2, IDS, v)),
            (f"command{keyed}", lambda d, v=vp: decode_command(d, 3, 2, v)),
            (f"ready{keyed}", lambda d, v=vp: decode_control(d, "ready", "t", 3, v)),
            (f"start{keyed}", lambda d, v=v4: decode_control(d, "start", "t", "plant", v)),
        ]
    return out


def _check_all(creds, data: bytes) -> None:
    for _, decode in _decoders(creds):
        try:
            decode(data)
        except WireError:
            pass   # refused with a reason: what the processes count and drop
    # the stateful gates count instead of raising
    inbox = Inbox("t", 2, IDS, senders=[3], verifier=creds["robot-4"][1])
    assert inbox.offer(data) is None or inbox.latest
    gate = ControlGate("start", "t", creds["robot-4"][1], Counter())
    gate.offer(data, "plant")
    try:
        claimed_id(data.decode("utf-8", "replace"))
    except WireError:
        pass


@FUZZ
@given(data=st.binary(max_size=600))
def test_random_bytes_are_refused_or_taken(creds, data):
    _check_all(creds, data)


@FUZZ
@given(kind=st.sampled_from(["est", "meas", "cmd", "ready", "start"]),
       edits=st.lists(st.tuples(st.sampled_from(["flip", "cut", "insert", "drop"]),
                                st.floats(0, 1), st.integers(0, 255)), min_size=1, max_size=6))
def test_mutated_genuine_messages_are_refused_or_taken(creds, kind, edits):
    data = bytearray(_genuine(creds)[kind])
    for op, where, byte in edits:
        q = min(int(where * len(data)), max(len(data) - 1, 0))
        if op == "flip" and data:
            data[q] ^= 1 << (byte % 8)
        elif op == "cut":
            del data[q:]
        elif op == "insert":
            data.insert(q, byte)
        elif op == "drop" and data:
            del data[q]
    _check_all(creds, bytes(data))


JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=5)
                    | st.dictionaries(st.text(max_size=6), inner, max_size=5), max_leaves=20)
def _templates() -> dict[str, dict]:
    """A valid unsigned document of each JSON kind (what the decoders check, field by
    field)."""
    now = time.time()
    return {
        "meas": {"step": 4, "pos": [0.5, 1.0], "wall": now,
                 "near": [[1, 0.0, 0.0, 0.1, 0.0], [3, 1.0, 1.0, 0.0, 0.0]]},
        "cmd": {"step": 7, "sender": 3, "u": [0.1, -0.2]},
        "ready": {"v": 1, "kind": "ready", "team": "t", "sender": 3, "wall": now,
                  "nonce": "a" * 32},
        "start": {"v": 1, "kind": "start", "team": "t", "sender": "plant", "wall": now,
                  "t0": now + 1, "nonces": {"4": "b" * 32}},
    }


def _containers(value):
    """Every non-empty list and object in a JSON value, outermost first."""
    if isinstance(value, (list, dict)) and value:
        yield value
        for v in (value.values() if isinstance(value, dict) else value):
            yield from _containers(v)


@FUZZ
@given(kind=st.sampled_from(["meas", "cmd", "ready", "start"]),
       changes=st.lists(st.tuples(st.integers(0, 7), st.booleans(), JSON), max_size=4),
       nested=st.tuples(st.integers(0, 7), JSON))
def test_genuine_documents_with_fields_replaced_are_refused_or_checked(creds, kind, changes,
                                                                        nested):
    """A valid document of each kind with fields replaced by anything (or removed), at the
    top or one level down (a proximity row, a nonce): without keys each decoder either
    refuses it or returns values that pass its own checks; with keys, always refused."""
    doc = _templates()[kind]
    fields = sorted(doc)
    for q, remove, value in changes:
        name = fields[q % len(fields)]
        if remove:
            doc.pop(name, None)
        else:
            doc[name] = value
    q, value = nested   # one element of any list or object inside, at any depth
    inside = list(_containers(doc))[1:]
    if inside:
        inner = inside[q % len(inside)]
        keys = sorted(inner) if isinstance(inner, dict) else range(len(inner))
        inner[list(keys)[q % len(inner)]] = value
    data = json.dumps(doc).encode()
    for name, decode in _decoders(creds):
        try:
            out = decode(data)
        except WireError:
            continue
        assert name.endswith("False"), name   # with keys an unsigned document never passes
        if name.startswith("measurement"):
            step, pos, _, near = out
            assert type(step) is int and step >= 0 and np.isfinite(pos).all()
            assert near is None or all(np.isfinite(r).all() for r in near.values())
        if name.startswith("command"):
            assert type(out[0]) is int and np.isfinite(out[1]).all() and out[1].shape == (2,)
        if name.startswith(("ready", "start")):
            assert math.isfinite(out["wall"])
