"""The control plane (start-up handshake), the plant's and robots' JSON messages, and a
process that gives up: its log first, then one line and exit status 4."""

from __future__ import annotations

import json
import time
from collections import Counter

import numpy as np
import pytest

from swarmftc.runtime.auth import generate_team_keys, load_credentials
from swarmftc.runtime.control import (
    WINDOW,
    ControlGate,
    decode_control,
    encode_control,
    new_nonce,
)
from swarmftc.runtime.messages import claimed_id, decode_command, decode_measurement
from swarmftc.runtime.wire import REASONS, WireError

IDS = (1, 2, 3)


@pytest.fixture(scope="module")
def creds(tmp_path_factory):
    keys = tmp_path_factory.mktemp("keys")
    generate_team_keys(IDS, keys, "hmac")
    return {name: load_credentials(keys, name) for name in
            ("plant", "robot-1", "robot-2", "robot-3")}


def _start(creds, nonces, wall=None, t0=None, signer="plant"):
    now = time.time() if wall is None else wall
    return encode_control("start", "t", "plant", {"t0": now + 0.5 if t0 is None else t0,
                                                  "nonces": nonces},
                          creds[signer][0],
                          [r for r in ("robot-1", "robot-2", "robot-3") if r != signer], wall=now)


def test_start_and_ready_round_trip(creds):
    nonce = new_nonce()
    ready = encode_control("ready", "t", 2, {"nonce": nonce}, creds["robot-2"][0], ["plant"])
    assert decode_control(ready, "ready", "t", 2, creds["plant"][1])["nonce"] == nonce
    start = decode_control(_start(creds, {"2": nonce}), "start", "t", "plant",
                           creds["robot-2"][1])
    assert start["nonces"] == {"2": nonce} and start["t0"] > time.time()
    plain = encode_control("ready", "t", 2, {"nonce": nonce})   # no keys: format checks only
    with pytest.raises(WireError, match="malformed"):   # a ready where a start goes
        decode_control(plain, "start", "t", "plant")


@pytest.mark.parametrize("make,reason", [
    (lambda c: json.dumps({"t0": time.time()}).encode(), "bad_signature"),   # unsigned
    (lambda c: _start(c, {"2": "0" * 32}, signer="robot-3"), "bad_signature"),  # a member's
    (lambda c: _start(c, {"2": "0" * 32}, wall=time.time() - 2 * WINDOW), "stale"),
    (lambda c: _start(c, {"2": "0" * 32}, wall=time.time() + 2 * WINDOW), "stale"),
    (lambda c: _start(c, {"2": "xyz"}), "malformed"),
    (lambda c: _start(c, {"2": "0" * 32}, t0=float("nan")), "malformed"),
    (lambda c: _start(c, {"2": "0" * 32}, t0=time.time() + 2 * WINDOW), "malformed"),
    (lambda c: encode_control("ready", "t", 1, {"nonce": "0" * 32}, c["robot-1"][0],
                              ["robot-2"]), "bad_signature"),        # robot 1's, not the plant's
    (lambda c: encode_control("start", "u", "plant", {"t0": time.time(), "nonces": {}},
                              c["plant"][0], ["robot-2"]), "team"),
])
def test_bad_control_messages_are_refused_with_their_reason(creds, make, reason):
    with pytest.raises(WireError) as err:
        decode_control(make(creds), "start", "t", "plant", creds["robot-2"][1])
    assert err.value.reason == reason and reason in REASONS


def test_the_gate_takes_each_sender_fresh_and_in_order(creds):
    dropped = Counter()
    gate = ControlGate("ready", "t", creds["plant"][1], dropped)
    sign = creds["robot-1"][0]
    now = time.time()
    first = encode_control("ready", "t", 1, {"nonce": "a" * 32}, sign, ["plant"], wall=now)
    later = encode_control("ready", "t", 1, {"nonce": "a" * 32}, sign, ["plant"],
                           wall=now + 0.1)
    assert gate.offer(first, 1) is not None
    assert gate.offer(first, 1) is None               # replayed
    assert gate.offer(later, 1) is not None
    assert gate.offer(first, 1) is None               # older than the newest taken
    assert gate.offer(first, 2) is None               # robot 1's, claimed as robot 2's
    assert dropped == {"control_old_sequence": 2, "control_bad_signature": 1}


def test_measurement_and_command_decoders():
    meas = json.dumps({"step": 4, "pos": [0.5, 1.0], "wall": 1.5,
                       "near": [[1, 0.0, 0.0, 0.1, 0.0], [3, 1.0, 1.0, 0.0, 0.0]]}).encode()
    step, pos, sent, near = decode_measurement(meas, 2, IDS)
    assert (step, pos.tolist(), sent) == (4, [0.5, 1.0], 1.5)
    assert near[1].tolist() == [[0.0, 0.0], [0.1, 0.0]] and set(near) == {1, 3}
    cmd = json.dumps({"step": 7, "sender": 3, "u": [0.1, -0.2]}).encode()
    assert decode_command(cmd, 3, 2)[0] == 7
    for bad, claimed in [(cmd, 2), (b"[1, 2]", 3), (b'{"step": -1, "sender": 3, "u": [0, 0]}', 3),
                         (b'{"step": true, "sender": 3, "u": [0, 0]}', 3),
                         (b'{"step": 1, "sender": 3, "u": [0, NaN]}', 3)]:
        with pytest.raises(WireError):
            decode_command(bad, claimed, 2)
    for bad in [b'{"pos": [0, 0]}', b'{"step": 1, "pos": [0, 0], "near": [[9, 0, 0, 0, 0]]}',
                b'{"step": 1, "pos": [0, 0], "wall": "x"}', b"\xff"]:
        with pytest.raises(WireError):
            decode_measurement(bad, 2, IDS)
    assert claimed_id("swarmftc/t/cmd/12") == 12
    with pytest.raises(WireError):
        claimed_id("swarmftc/t/cmd/x")


def test_a_robot_without_a_start_gives_up_with_its_log(tmp_path, monkeypatch):
    """No plant: the robot announces itself ready until START_TIMEOUT, then writes its log
    and the command says why in one line and exits with status 4 (no traceback)."""
    pytest.importorskip("zenoh")
    from typer.testing import CliRunner

    from conftest import base_dict
    from swarmftc.cli import app
    from swarmftc.runtime import robot_proc
    from swarmftc.runtime.launch import _free_ports
    from test_scenario_errors import _toml

    path = tmp_path / "s.toml"
    path.write_text(_toml(base_dict(sim={"duration": 1.0, "dt": 0.01}, faults=[])))
    monkeypatch.setattr(robot_proc, "START_TIMEOUT", 0.5)
    port = _free_ports(1)[0]
    res = CliRunner().invoke(app, ["robot", "--scenario", str(path), "--id", "1", "--listen",
                                   f"tcp/127.0.0.1:{port}", "--connect",
                                   f"tcp/127.0.0.1:{port + 1}", "--peers", "0", "--out",
                                   str(tmp_path)])
    assert res.exit_code == 4, res.output
    assert "Traceback" not in res.output and "no start signal" in res.output
    log = np.load(tmp_path / "robot-1.npz")
    assert "no start signal" in str(log["gave_up"])
    assert np.isnan(log["r_norm"]).all()   # it ran no period
