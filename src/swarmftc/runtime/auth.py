"""Message authentication: every member (each robot and the plant) authenticates what it
sends with keys of its own, and receivers check the claimed sender.

Two schemes, chosen when the keys are made (``generate_team_keys(..., scheme=)``; the key
directory's ``team.json`` says which, so processes need no flag):

- ``"hmac"`` (default): a secret per pair of members. A message carries one 16-byte
  HMAC-SHA256 tag per intended recipient (a robot's estimate: its out-neighbours; a
  command: the plant; a measurement: its robot). Only the sender and that recipient know
  the pair's secret, so no third member and no outsider can forge or alter a message, and a
  robot can publish only as itself. About 2 us per tag here, against about 150 us for an
  Ed25519 verification: what lets 20 robots at 100 Hz share 2 cores.
- ``"ed25519"``: a signing key per member, public keys in ``team-public.json``. Also
  non-repudiable (a receiver can prove to others who signed), at 30 us per signature and
  about 150 us per verification.

Either way the tag or signature covers the whole message (team, sender, sequence number,
step, roster, values); replays are refused by the sequence-number check. Transport
encryption (Zenoh TLS) can be added underneath; it is not needed for integrity.

Files: ``team.json`` ``{"scheme": ..., "members": ["robot-1", ..., "plant"]}``; for
``hmac`` one ``<member>.links.json`` per member ``{other member: hex secret}`` (mode 0600);
for ``ed25519`` ``<member>.key`` (raw 32-byte private key, mode 0600) and
``team-public.json`` ``{member: hex public key}``.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
import struct
from collections.abc import Iterable
from pathlib import Path

from ..errors import MissingExtra, ScenarioError
from ..extras import missing

try:
    from cryptography.exceptions import InvalidSignature
    from cryptography.hazmat.primitives.asymmetric.ed25519 import (
        Ed25519PrivateKey,
        Ed25519PublicKey,
    )
except ImportError:
    raise MissingExtra("runtime", "swarmftc.runtime (message authentication)",
                       missing("runtime") or ["cryptography"]) from None

SIG_BYTES = 64


def member(robot_id: int | None) -> str:
    return "plant" if robot_id is None else f"robot-{robot_id}"


SCHEMES = ("hmac", "ed25519")
TAG_BYTES = 16
_ENTRY = struct.Struct("<H16s")
_COUNT = struct.Struct("<H")


def _write_secret(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


def generate_team_keys(ids: Iterable[int], directory: str | Path,
                       scheme: str = "hmac") -> Path:
    """Make every member's keys (module docstring) in ``directory``; returns ``team.json``."""
    if scheme not in SCHEMES:
        raise ValueError(f"scheme {scheme!r}: one of {SCHEMES}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    members = [*(member(i) for i in ids), member(None)]
    if scheme == "hmac":
        pair = {frozenset((a, b)): secrets.token_bytes(32)
                for q, a in enumerate(members) for b in members[q + 1:]}
        for a in members:
            links = {b: pair[frozenset((a, b))].hex() for b in members if b != a}
            _write_secret(directory / f"{a}.links.json", json.dumps(links).encode())
    else:
        public = {}
        for name in members:
            key = Ed25519PrivateKey.generate()
            _write_secret(directory / f"{name}.key", key.private_bytes_raw())
            public[name] = key.public_key().public_bytes_raw().hex()
        (directory / "team-public.json").write_text(json.dumps(public, indent=1))
    team = directory / "team.json"
    team.write_text(json.dumps({"scheme": scheme, "members": members}, indent=1))
    return team


KEYS_VALID = ("a team key directory written by swarmftc launch or "
              "swarmftc.runtime.auth.generate_team_keys (team.json and this member's keys)")


def load_credentials(directory: str | Path, name: str):
    """``(signer, verifier)`` of member ``name`` from a key directory, whatever its scheme.

    A missing or unreadable file, a file that is not what ``generate_team_keys`` writes,
    or a directory without ``name`` raises :class:`~swarmftc.errors.ScenarioError` (key
    ``--keys``) naming the file and what is wrong."""
    directory = Path(directory)

    def bad(file: str, problem: str) -> ScenarioError:
        return ScenarioError("<command line>", "--keys", str(directory), KEYS_VALID,
                             f"{directory / file}: {problem}")

    def read(file: str, parse):
        try:
            return parse((directory / file).read_bytes())
        except FileNotFoundError:
            raise bad(file, "no such file") from None
        except OSError as exc:
            raise bad(file, exc.strerror or str(exc)) from None
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise bad(file, f"not a key file of this scheme ({type(exc).__name__}: "
                            f"{exc})") from None

    team = read("team.json", json.loads)
    if not isinstance(team, dict) or team.get("scheme") not in SCHEMES \
            or not isinstance(team.get("members"), list):
        raise bad("team.json", f"not a team file: needs 'scheme' (one of {SCHEMES}) and "
                               "'members'")
    if name not in team["members"]:
        raise bad("team.json", f"{name!r} is not a member (members: "
                               f"{', '.join(map(str, team['members']))})")
    if team["scheme"] == "hmac":
        links = read(f"{name}.links.json",
                     lambda raw: {k: bytes.fromhex(v) for k, v in json.loads(raw).items()})
        absent = [m for m in team["members"] if m != name and m not in links]
        if absent:
            raise bad(f"{name}.links.json", f"no secret shared with {', '.join(absent)}")
        return MacSigner(name, team["members"], links), MacVerifier(name, team["members"],
                                                                    links)
    signer = read(f"{name}.key", lambda raw: Signer(directory / f"{name}.key", raw))
    return signer, read("team-public.json",
                        lambda raw: Verifier(directory / "team-public.json", raw))


class Signer:
    """Ed25519: appends a 64-byte signature (recipients do not matter)."""

    def __init__(self, path: str | Path, raw: bytes | None = None):
        self._key = Ed25519PrivateKey.from_private_bytes(
            Path(path).read_bytes() if raw is None else raw)

    def sign(self, data: bytes, to: Iterable[str] = ()) -> bytes:
        return data + self._key.sign(data)


class Verifier:
    def __init__(self, team_file: str | Path, raw: bytes | None = None):
        text = Path(team_file).read_bytes() if raw is None else raw
        self._keys = {name: Ed25519PublicKey.from_public_bytes(bytes.fromhex(h))
                      for name, h in json.loads(text).items()}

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


def _tag(secret: bytes, body: bytes) -> bytes:
    return hmac.new(secret, body, hashlib.sha256).digest()[:TAG_BYTES]


class MacSigner:
    """Pairwise HMAC: appends ``(recipient index uint16, 16-byte tag)`` per recipient, then
    the count as uint16 (little-endian)."""

    def __init__(self, name: str, members: list[str], links: dict[str, bytes]):
        self.name, self._index, self._links = name, {m: q for q, m in enumerate(members)}, links

    def sign(self, data: bytes, to: Iterable[str] = ()) -> bytes:
        to = list(to)
        parts = [data]
        for r in to:
            parts.append(_ENTRY.pack(self._index[r], _tag(self._links[r], data)))
        parts.append(_COUNT.pack(len(to)))
        return b"".join(parts)


class MacVerifier:
    def __init__(self, name: str, members: list[str], links: dict[str, bytes]):
        self.name, self._links = name, links
        self._me = members.index(name)

    def check(self, name: str, data: bytes) -> bytes:
        """The message without its tags, if it carries ``name``'s tag for this member."""
        from .wire import WireError

        secret = self._links.get(name)
        if secret is None:
            raise WireError("bad_signature", f"no shared key with {name}")
        if len(data) < _COUNT.size:
            raise WireError("bad_signature", "message too short to carry tags")
        (count,) = _COUNT.unpack_from(data, len(data) - _COUNT.size)
        start = len(data) - _COUNT.size - count * _ENTRY.size
        if count == 0 or start < 0:
            raise WireError("bad_signature", f"no tags for {self.name}")
        body = data[:start]
        for q in range(count):
            idx, tag = _ENTRY.unpack_from(data, start + q * _ENTRY.size)
            if idx == self._me:
                if hmac.compare_digest(tag, _tag(secret, body)):
                    return body
                break
        raise WireError("bad_signature", f"not authenticated by {name} for {self.name}")
