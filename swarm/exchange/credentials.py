"""Who may speak for whom: each member's Ed25519 signing key and the swarm's roster of public keys.

A swarm's credentials are a folder: ``roster.json`` (``{"members": {agent_id: public key hex}}``)
is public and goes to every host; ``<agent_id>.key`` (``{"id": ..., "private_key": hex}``, mode
600) goes to that agent's host only. A message is attributable to a member when its signature
verifies under the roster's key for the id it claims (docs/wire.md, "Signature").

>>> roster, keys = generate(["r1", "r2"])
>>> signature = keys["r1"].sign(b"hello")
>>> roster.verify("r1", signature, b"hello"), roster.verify("r2", signature, b"hello")
(True, False)
>>> roster.verify("stranger", signature, b"hello")
False
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

from swarm.exchange.keys import validate_id

ROSTER = "roster.json"
SIGNATURE_BYTES = 64


class CredentialError(ValueError):
    """A key or roster file that cannot be used: the message is one readable line."""


class Identity:
    """One member's private key: signs what it sends."""

    def __init__(self, agent_id: str, private_key: Ed25519PrivateKey) -> None:
        self.agent_id = validate_id(agent_id, "agent_id")
        self._key = private_key

    @classmethod
    def generate(cls, agent_id: str) -> Identity:
        return cls(agent_id, Ed25519PrivateKey.generate())

    @classmethod
    def from_seed(cls, agent_id: str, seed: bytes) -> Identity:
        """The identity of a 32-byte private key (RFC 8032), e.g. the example key of the docs."""
        return cls(agent_id, Ed25519PrivateKey.from_private_bytes(seed))

    @property
    def public_key(self) -> bytes:
        return self._key.public_key().public_bytes(Encoding.Raw, PublicFormat.Raw)

    def sign(self, data: bytes) -> bytes:
        """The 64-byte Ed25519 signature of ``data`` (deterministic: the same bytes each time)."""
        return self._key.sign(data)

    def save(self, path: str | Path) -> Path:
        """Write the key, readable by its owner only."""
        path = Path(path)
        seed = self._key.private_bytes_raw().hex()
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            json.dump({"id": self.agent_id, "private_key": seed}, f)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Identity:
        data = _read_json(path, "key")
        try:
            return cls.from_seed(str(data["id"]), bytes.fromhex(data["private_key"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise CredentialError(f"key file {path}: not an Ed25519 key ({exc})") from None


class Roster:
    """The members of a swarm and their public keys: verifies who sent what."""

    def __init__(self, members: dict[str, bytes]) -> None:
        self._keys: dict[str, Ed25519PublicKey] = {}
        self.members = dict(members)
        for agent_id, key in self.members.items():
            validate_id(agent_id, "agent_id")
            self._keys[agent_id] = Ed25519PublicKey.from_public_bytes(key)

    def __contains__(self, agent_id: object) -> bool:
        return agent_id in self._keys

    def verify(self, agent_id: str, signature: bytes, data: bytes) -> bool:
        """Whether ``signature`` is ``agent_id``'s over ``data`` (False for a stranger)."""
        key = self._keys.get(agent_id)
        if key is None or len(signature) != SIGNATURE_BYTES:
            return False
        try:
            key.verify(signature, data)
        except InvalidSignature:
            return False
        return True

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        members = {agent_id: key.hex() for agent_id, key in sorted(self.members.items())}
        path.write_text(json.dumps({"members": members}, indent=1) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> Roster:
        data = _read_json(path, "roster")
        try:
            return cls({str(a): bytes.fromhex(k) for a, k in data["members"].items()})
        except (KeyError, TypeError, AttributeError, ValueError) as exc:
            raise CredentialError(f"roster {path}: not a roster of public keys ({exc})") from None


def generate(ids: Iterable[str]) -> tuple[Roster, dict[str, Identity]]:
    """New keys for ``ids`` and the roster that names them."""
    keys = {agent_id: Identity.generate(agent_id) for agent_id in ids}
    return Roster({a: k.public_key for a, k in keys.items()}), keys


def provision(folder: str | Path, ids: Iterable[str]) -> Path:
    """Make a swarm's credentials in ``folder``: ``roster.json`` and one ``<id>.key`` per id."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    roster, keys = generate(ids)
    for agent_id, key in keys.items():
        key.save(folder / f"{agent_id}.key")
    return roster.save(folder / ROSTER)


def _read_json(path: str | Path, what: str) -> dict:
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise CredentialError(f"cannot read {what} file {path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise CredentialError(f"{what} file {path} is not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise CredentialError(f"{what} file {path} must hold a JSON object")
    return data
