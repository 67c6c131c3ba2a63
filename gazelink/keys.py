"""A site's long-term CURVE identity and the peers it trusts, kept like SSH keeps them.

The config directory (GAZELINK_CONFIG_DIR, else $XDG_CONFIG_HOME/gazelink, else
~/.config/gazelink; mode 0700) holds:

- `site.key`: this site's key pair, two lines of Z85 text (public, secret), mode 0600; made on
  first use, never overwritten.
- `trusted_peers`: one line per trusted site, `SITE PUBLIC_KEY [ADDRESS]`, mode 0600. A site's
  id is bound to its key: the hub and the transport's ZAP handler admit only these keys, and a
  key publishes only under its own site id.

An invitation is one line to paste at the other site: `gazelink1:SITE,ADDRESS,PUBLIC_KEY,CHECK`,
where CHECK (4 hex digits of a SHA-256 over the rest) catches a truncated or mistyped paste,
which would otherwise be a valid but wrong key that silently never connects.

No zmq here: keys are made by the transport module (`curve_keypair`), so this module is plain
file handling.
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path

from gazelink.errors import UserError
from gazelink.protocol.messages import SITE_ID_PATTERN
from gazelink.protocol.transport import CurveKeys, curve_keypair, is_z85_key, key_fingerprint

KEY_FILE = "site.key"
PEERS_FILE = "trusted_peers"
INVITE_PREFIX = "gazelink1:"
_ADDRESS_RE = re.compile(r"^tcp://[A-Za-z0-9.\-\[\]:*]+:\d{1,5}$")


class KeysError(UserError, ValueError):
    """A key file, peer entry or invitation that is malformed (a user error: one line, exit 2)."""


def config_dir(explicit: str | os.PathLike[str] | None = None) -> Path:
    """Where the keys live: `explicit`, else GAZELINK_CONFIG_DIR, else the XDG config home."""
    if explicit:
        return Path(explicit)
    if env := os.environ.get("GAZELINK_CONFIG_DIR"):
        return Path(env)
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "gazelink"


def fingerprint(public: bytes) -> str:
    """A short, speakable digest of a public key (compare it on the phone, like SSH's)."""
    return key_fingerprint(public)


@dataclass(frozen=True, slots=True)
class TrustedPeer:
    site_id: str
    public: bytes  # Z85, 40 characters
    address: str = ""  # where it was said to listen, from its invitation (informational)


@dataclass(frozen=True, slots=True)
class Invitation:
    site_id: str
    address: str
    public: bytes

    def __str__(self) -> str:
        body = f"{self.site_id},{self.address},{self.public.decode('ascii')}"
        return f"{INVITE_PREFIX}{body},{_check(body)}"

    @staticmethod
    def parse(text: str) -> Invitation:
        text = text.strip()
        if not text.startswith(INVITE_PREFIX):
            raise KeysError(f"not a gazelink invitation (it starts with {INVITE_PREFIX!r}): {text[:40]!r}")
        parts = text[len(INVITE_PREFIX):].split(",")
        if len(parts) != 4:
            raise KeysError("invitation is cut short or has extra parts; paste the whole line")
        site, address, key, check = parts
        if _check(f"{site},{address},{key}") != check:
            raise KeysError("invitation's check digits do not match: it was mistyped or cut; paste it again")
        return Invitation(_site(site), _address(address), _key(key.encode("ascii"), "invitation"))


def _check(body: str) -> str:
    return hashlib.sha256(body.encode("utf-8")).hexdigest()[:4]


def _site(site_id: str) -> str:
    if not re.fullmatch(SITE_ID_PATTERN, site_id):
        raise KeysError(f"site id {site_id!r}: expected lower-case letters, digits, '-' or '_' (up to 32)")
    return site_id


def _address(address: str) -> str:
    if not _ADDRESS_RE.match(address):
        raise KeysError(f"address {address!r}: expected tcp://HOST:PORT")
    return address


def _key(key: bytes, where: str) -> bytes:
    if not is_z85_key(key):
        raise KeysError(f"{where}: {key[:48]!r} is not a CURVE public key (40 characters of Z85)")
    return key


def _write_private(path: Path, text: str) -> None:
    """Write owner-only, atomically: a crash never leaves half a key file."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(text)
    os.replace(tmp, path)


class KeyStore:
    """One site's key pair and its trusted peers, in one config directory."""

    def __init__(self, directory: str | os.PathLike[str] | None = None) -> None:
        self.directory = config_dir(directory)

    @property
    def key_path(self) -> Path:
        return self.directory / KEY_FILE

    @property
    def peers_path(self) -> Path:
        return self.directory / PEERS_FILE

    def _ensure_dir(self) -> None:
        self.directory.mkdir(mode=0o700, parents=True, exist_ok=True)

    def keys(self) -> CurveKeys:
        """This site's key pair, made (owner-only) on first use."""
        if not self.key_path.exists():
            self._ensure_dir()
            pair = curve_keypair()
            _write_private(self.key_path, f"{pair.public.decode()}\n{pair.secret.decode()}\n")
            return pair
        mode = self.key_path.stat().st_mode & 0o777
        if mode & 0o077:
            raise KeysError(f"{self.key_path} is readable by others (mode {mode:o}); run: chmod 600 {self.key_path}")
        lines = self.key_path.read_text(encoding="ascii", errors="replace").split()
        if len(lines) != 2 or not all(is_z85_key(x.encode()) for x in lines):
            raise KeysError(f"{self.key_path} is not a gazelink key file (two lines of 40 Z85 characters)")
        return CurveKeys(lines[0].encode(), lines[1].encode())

    def peers(self) -> dict[str, TrustedPeer]:
        """The trusted peers by site id (empty when none were trusted yet)."""
        if not self.peers_path.exists():
            return {}
        out: dict[str, TrustedPeer] = {}
        for n, line in enumerate(self.peers_path.read_text(encoding="utf-8").splitlines(), 1):
            fields = line.split()
            if not fields or fields[0].startswith("#"):  # only whole-line comments: Z85 keys hold '#'
                continue
            where = f"{self.peers_path}:{n}"
            if len(fields) not in (2, 3):
                raise KeysError(f"{where}: expected SITE PUBLIC_KEY [ADDRESS]")
            try:
                site = _site(fields[0])
            except KeysError as exc:
                raise KeysError(f"{where}: {exc}") from None
            out[site] = TrustedPeer(site, _key(fields[1].encode(), where), fields[2] if len(fields) == 3 else "")
        return out

    def _save_peers(self, peers: dict[str, TrustedPeer]) -> None:
        self._ensure_dir()
        lines = ["# gazelink trusted peers: SITE PUBLIC_KEY [ADDRESS]; `gazelink keys trust|revoke` edits this"]
        lines += [f"{p.site_id} {p.public.decode()} {p.address}".rstrip() for p in peers.values()]
        _write_private(self.peers_path, "\n".join(lines) + "\n")

    def trust(self, peer: TrustedPeer, *, replace: bool = False) -> bool:
        """Add a peer; False when the same key was already trusted for that site. A different
        key for a trusted site is refused unless `replace` (a changed key is how an impostor looks)."""
        peers = self.peers()
        old = peers.get(peer.site_id)
        if old is not None and old.public == peer.public:
            if old.address != peer.address and peer.address:
                peers[peer.site_id] = peer
                self._save_peers(peers)
            return False
        if old is not None and not replace:
            raise KeysError(f"site {peer.site_id!r} is already trusted with another key "
                            f"({fingerprint(old.public)}); revoke it first or pass --replace")
        for other in peers.values():
            if other.public == peer.public and other.site_id != peer.site_id:
                raise KeysError(f"that key is already trusted as site {other.site_id!r}: one key, one site")
        peers[peer.site_id] = peer
        self._save_peers(peers)
        return True

    def revoke(self, site_id: str) -> TrustedPeer:
        peers = self.peers()
        if site_id not in peers:
            raise KeysError(f"site {site_id!r} is not trusted (see `gazelink keys list`)")
        gone = peers.pop(site_id)
        self._save_peers(peers)
        return gone

    def invitation(self, site_id: str, address: str) -> Invitation:
        return Invitation(_site(site_id), _address(address), self.keys().public)
