"""Message authentication: every member (each robot and the plant) signs what it sends with
its own Ed25519 key; receivers verify with the sender's public key from the team file.

Why signatures rather than a shared secret (HMAC) or transport security alone: with
per-member keys a robot can publish only as itself. Even a teammate cannot forge another
robot's estimates, and an outsider without a key cannot inject anything. The signature
covers the whole message (team, sender, sequence number, step, roster, values), so a
captured message cannot be altered; replays are refused by the sequence number check.
Transport encryption (Zenoh TLS) can be added underneath; it is not needed for integrity.

Files (``generate_team_keys``): ``<name>.key`` (raw 32-byte private key, mode 0600) per
member, named ``robot-<id>`` or ``plant``, and ``team-public.json``
``{"robot-1": hex, ..., "plant": hex}``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import (
    Ed25519PrivateKey,
    Ed25519PublicKey,
)

SIG_BYTES = 64


def member(robot_id: int | None) -> str:
    return "plant" if robot_id is None else f"robot-{robot_id}"


def generate_team_keys(ids: Iterable[int], directory: str | Path) -> Path:
    """Write a private key per robot and for the plant, and the public team file."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    public = {}
    for name in [*(member(i) for i in ids), member(None)]:
        key = Ed25519PrivateKey.generate()
        path = directory / f"{name}.key"
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(key.private_bytes_raw())
        public[name] = key.public_key().public_bytes_raw().hex()
    team = directory / "team-public.json"
    team.write_text(json.dumps(public, indent=1))
    return team


class Signer:
    def __init__(self, path: str | Path):
        self._key = Ed25519PrivateKey.from_private_bytes(Path(path).read_bytes())

    def sign(self, data: bytes) -> bytes:
        return data + self._key.sign(data)


class Verifier:
    def __init__(self, team_file: str | Path):
        self._keys = {name: Ed25519PublicKey.from_public_bytes(bytes.fromhex(h))
                      for name, h in json.loads(Path(team_file).read_text()).items()}

    def check(self, name: str, data: bytes) -> bytes:
        """The message without its signature, if ``name`` signed it; else raises."""
        from .wire import WireError

        key = self._keys.get(name)
        if key is None:
            raise WireError("bad_signature", f"no public key for {name}")
        if len(data) <= SIG_BYTES:
            raise WireError("bad_signature", "message too short to be signed")
        body, sig = data[:-SIG_BYTES], data[-SIG_BYTES:]
        try:
            key.verify(sig, body)
        except InvalidSignature:
            raise WireError("bad_signature", f"not signed by {name}") from None
        return body
