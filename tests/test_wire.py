"""Wire format v1: round trip, and every bad message dropped, counted and the robot fine."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from swarmftc.robot import EstimateMessage
from swarmftc.runtime import Inbox, WireError, decode_estimate, encode_estimate
from swarmftc.runtime.wire import REASONS, REPLAY_WINDOW

IDS = (1, 2, 3, 4, 5)


def _msg(sender=3, seq=10, roster=(1, 3, 4, 5), values=None):
    est = np.arange(len(roster) * 2, dtype=float).reshape(-1, 2) / 7 if values is None else values
    return EstimateMessage(sender, seq, seq - 1, tuple(roster), est)


def test_round_trip_keys_components_by_id():
    msg = _msg()
    data = encode_estimate(EstimateMessage(3, 10, 9, (1, 3, 4, 5), msg.estimates,
                                           ((2, 600, "isolated"),), drops=((4, 612),)),
                           "paper", 0.01)
    back = decode_estimate(data, "paper", 2, IDS)
    assert (back.sender, back.seq, back.step, back.roster) == (3, 10, 9, (1, 3, 4, 5))
    assert back.excluded == ((2, 600, "isolated"),) and back.drops == ((4, 612),)
    np.testing.assert_array_equal(back.estimates, msg.estimates)
    header = json.loads(data[8:8 + struct.unpack_from("<I", data, 4)[0]])
    assert header["v"] == 1 and header["excluded"][0]["robot"] == 2 and header["time"] == 0.09


def _corrupt(data: bytes, **changes) -> bytes:
    size = struct.unpack_from("<I", data, 4)[0]
    header = json.loads(data[8:8 + size])
    header.update(changes)
    raw = json.dumps(header).encode()
    return data[:4] + struct.pack("<I", len(raw)) + raw + data[8 + size:]


@pytest.mark.parametrize("mutate,reason", [
    (lambda d: b"XXXX" + d[4:], "malformed"),
    (lambda d: d[:6], "malformed"),
    (lambda d: d[:8] + b"{not json" + d[17:], "malformed"),
    (lambda d: _corrupt(d, v=2), "version"),
    (lambda d: _corrupt(d, team="rogue"), "team"),
    (lambda d: _corrupt(d, sender=9), "unknown_sender"),
    (lambda d: _corrupt(d, roster=[1, 3, 4, 7]), "unknown_sender"),
    (lambda d: _corrupt(d, seq="10"), "malformed"),
    (lambda d: d[:-8], "wrong_length"),
    (lambda d: _corrupt(d, n=3), "wrong_length"),
    (lambda d: _corrupt(d, drops=[{"robot": 9, "step": 40}]), "unknown_sender"),
    (lambda d: _corrupt(d, drops=[{"robot": 2, "step": -1}]), "malformed"),
    (lambda d: _corrupt(d, drops=[{"robot": 2, "step": "40"}]), "malformed"),
    (lambda d: _corrupt(d, drops=[{"robot": 2}]), "malformed"),
    (lambda d: _corrupt(d, drops={"robot": 2}), "malformed"),
])
def test_bad_messages_raise_with_their_reason(mutate, reason):
    data = mutate(encode_estimate(_msg(), "paper", 0.01))
    with pytest.raises(WireError) as info:
        decode_estimate(data, "paper", 2, IDS)
    assert info.value.reason == reason and reason in REASONS


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values_are_refused(bad):
    values = np.ones((4, 2))
    values[2, 1] = bad
    with pytest.raises(WireError) as info:
        decode_estimate(encode_estimate(_msg(values=values), "paper", 0.01), "paper", 2, IDS)
    assert info.value.reason == "not_finite"


def test_inbox_keeps_the_latest_and_counts_drops(caplog):
    inbox = Inbox("paper", 2, IDS, senders=[3, 4])
    assert inbox.offer(encode_estimate(_msg(seq=5), "paper", 0.01)).seq == 5
    assert inbox.offer(encode_estimate(_msg(seq=5), "paper", 0.01)) is None      # replayed
    # overtaken, never taken: still taken, once; the newest stays the newest
    assert inbox.offer(encode_estimate(_msg(seq=4), "paper", 0.01)).seq == 4
    assert inbox.offer(encode_estimate(_msg(seq=4), "paper", 0.01)) is None      # replayed
    assert inbox.latest[3].seq == 5
    old = 5 - REPLAY_WINDOW
    assert inbox.offer(encode_estimate(_msg(seq=old), "paper", 0.01)) is None    # too old
    assert inbox.offer(encode_estimate(_msg(sender=1, seq=9), "paper", 0.01)) is None
    assert inbox.offer(b"garbage") is None
    nan = np.full((4, 2), np.nan)
    assert inbox.offer(encode_estimate(_msg(seq=6, values=nan), "paper", 0.01)) is None
    assert inbox.offer(encode_estimate(_msg(seq=7), "paper", 0.01)).seq == 7
    assert inbox.latest[3].seq == 7
    assert inbox.dropped == {"old_sequence": 3, "unknown_sender": 1, "malformed": 1,
                             "not_finite": 1}
    assert sum("dropped message" in r.message for r in caplog.records) == 6
    assert inbox.gaps == {3: 1}   # 4, 5, 7 taken: 6 (refused) counts as lost


def test_the_inbox_counts_the_messages_that_never_came():
    """gaps: per sender, the sequence numbers skipped and not filled later (a late
    message fills its gap; a replay or a refused message fills none)."""
    inbox = Inbox("paper", 2, IDS, senders=[3, 4])
    for seq in (10, 11, 14, 12, 12, 17):
        inbox.offer(encode_estimate(_msg(seq=seq), "paper", 0.01))
    inbox.offer(encode_estimate(_msg(sender=4, seq=3), "paper", 0.01))
    assert inbox.gaps == {3: 3, 4: 0}   # 13, 15 and 16 never came


def test_the_replay_window_forgets_only_what_has_fallen_out_of_it():
    """Over many messages, any sequence number taken within the window is refused again,
    one below the window is refused unseen, and the set it keeps stays bounded."""
    inbox = Inbox("paper", 2, IDS, senders=[3])
    for seq in range(1, 10 * REPLAY_WINDOW):
        assert inbox.offer(encode_estimate(_msg(seq=seq), "paper", 0.01)).seq == seq
    top = 10 * REPLAY_WINDOW - 1
    assert len(inbox._seen[3]) <= 2 * REPLAY_WINDOW
    for seq in (top, top - 1, top - REPLAY_WINDOW + 1, top - REPLAY_WINDOW, 1):
        assert inbox.offer(encode_estimate(_msg(seq=seq), "paper", 0.01)) is None
    assert inbox.dropped == {"old_sequence": 5}


@pytest.mark.parametrize("scheme", ["hmac", "ed25519"])
def test_only_the_claimed_sender_can_authenticate_a_message(tmp_path, scheme):
    """Robot 3's message verifies at robot 4 (a recipient); altered, claimed by another
    robot, forged by a third member (robot 5, with keys of its own) or unsigned, it does
    not."""
    from swarmftc.runtime.auth import generate_team_keys, load_credentials

    generate_team_keys(IDS, tmp_path, scheme)
    sign3, _ = load_credentials(tmp_path, "robot-3")
    sign5, _ = load_credentials(tmp_path, "robot-5")
    _, check4 = load_credentials(tmp_path, "robot-4")
    plain = encode_estimate(_msg(), "paper", 0.01)
    good = encode_estimate(_msg(), "paper", 0.01, signer=sign3, to=["robot-4", "robot-1"])
    assert decode_estimate(good, "paper", 2, IDS, check4).seq == 10
    assert check4.check("robot-3", good) == plain
    bad = [good[:20] + bytes([good[20] ^ 1]) + good[21:],             # altered
           encode_estimate(_msg(), "paper", 0.01, signer=sign5, to=["robot-4"]),  # forged
           plain]                                                      # unsigned
    for data in bad:
        with pytest.raises(WireError) as exc:
            decode_estimate(data, "paper", 2, IDS, check4)
        assert exc.value.reason in ("bad_signature", "malformed")
    with pytest.raises(WireError, match="bad_signature"):
        check4.check("robot-5", good)   # robot 3's message passed off as robot 5's
    if scheme == "hmac":  # tags are per recipient: robot 2 was not addressed
        _, check2 = load_credentials(tmp_path, "robot-2")
        with pytest.raises(WireError, match="bad_signature"):
            check2.check("robot-3", good)
        secret = (tmp_path / "robot-3.links.json").stat().st_mode & 0o777
        assert secret == 0o600


@pytest.mark.parametrize("scheme", ["hmac", "ed25519"])
def test_a_bad_key_directory_is_one_typed_error_naming_the_file(tmp_path, scheme):
    """Every way a key directory can be wrong (absent, not a team's, a member left out, a
    secret or key file damaged or missing) is a ScenarioError on ``--keys`` that names the
    file; never an OSError, KeyError or the cryptography library's ValueError."""
    from swarmftc.errors import ScenarioError
    from swarmftc.runtime.auth import generate_team_keys, load_credentials

    def refused(directory, name, words):
        with pytest.raises(ScenarioError) as exc:
            load_credentials(directory, name)
        assert exc.value.key == "--keys" and words in exc.value.problem, exc.value.problem
        return exc.value

    refused(tmp_path / "none", "robot-1", "team.json: no such file")
    keys = tmp_path / "k"
    generate_team_keys([1, 2, 3], keys, scheme)
    assert "robot-4" in refused(keys, "robot-4", "'robot-4' is not a member").problem
    own = "robot-2.links.json" if scheme == "hmac" else "robot-2.key"
    (keys / own).write_bytes(b"\x00 damaged")
    refused(keys, "robot-2", f"{own}: not a key file of this scheme")
    (keys / own).unlink()
    refused(keys, "robot-2", f"{own}: no such file")
    if scheme == "hmac":   # a secret with a teammate lost
        links = json.loads((keys / "robot-1.links.json").read_text())
        del links["robot-3"]
        (keys / "robot-1.links.json").write_text(json.dumps(links))
        refused(keys, "robot-1", "no secret shared with robot-3")
    (keys / "team.json").write_text('{"scheme": "rot13", "members": []}')
    refused(keys, "robot-1", "not a team file")
