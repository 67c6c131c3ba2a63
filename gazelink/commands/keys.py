"""`gazelink keys`: this site's CURVE key and the peers it trusts, like SSH's keys.

  gazelink keys show                                  this site's public key and fingerprint
  gazelink keys invite --site a --address tcp://HOST:PORT
                                                      one line to paste at the other site
  gazelink keys trust INVITATION [--replace]          trust the site in another site's invitation
  gazelink keys list                                  the trusted peers
  gazelink keys revoke SITE                           trust that site no more

The key pair is made on first use in the config directory (--config-dir, env
GAZELINK_CONFIG_DIR, else $XDG_CONFIG_HOME/gazelink or ~/.config/gazelink), owner-only."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from gazelink.commands.common import env_default, run_command
from gazelink.keys import Invitation, KeysError, KeyStore, TrustedPeer, fingerprint


def add_config_dir(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config-dir", default=env_default("CONFIG_DIR", None),
                   help="where this site's key and trusted peers live (env GAZELINK_CONFIG_DIR; "
                        "default $XDG_CONFIG_HOME/gazelink or ~/.config/gazelink)")


def add_security_options(p: argparse.ArgumentParser) -> None:
    """--insecure and --config-dir, for every command with sockets (see gazelink.security)."""
    p.add_argument("--insecure", action="store_true", default=env_default("INSECURE", "") == "1",
                   help="plaintext even beyond loopback (env GAZELINK_INSECURE=1; warns: anyone on that "
                        "network can read, inject and impersonate sites)")
    add_config_dir(p)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink keys", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_dir(p)
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    sub.add_parser("show", help="this site's public key and its fingerprint")
    invite = sub.add_parser("invite", help="one line for the other site to `gazelink keys trust`")
    invite.add_argument("--site", default=env_default("SITE", None), required=env_default("SITE", None) is None,
                        help="this site's id (env GAZELINK_SITE)")
    invite.add_argument("--address", required=True, help="where the other site reaches this one: tcp://HOST:PORT")
    trust = sub.add_parser("trust", help="trust the site an invitation names")
    trust.add_argument("invitation")
    trust.add_argument("--replace", action="store_true", help="replace a key already trusted for that site")
    sub.add_parser("list", help="the trusted peers")
    revoke = sub.add_parser("revoke", help="remove a trusted site")
    revoke.add_argument("site")
    return p


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    store = KeyStore(args.config_dir)
    if args.action == "show":
        keys = store.keys()
        print(f"{keys.public.decode()}  {fingerprint(keys.public)}  ({store.key_path})")
    elif args.action == "invite":
        print(store.invitation(args.site, args.address))
    elif args.action == "trust":
        inv = Invitation.parse(args.invitation)
        if inv.public == store.keys().public:
            raise KeysError("that invitation is this site's own; paste it at the other site")
        added = store.trust(TrustedPeer(inv.site_id, inv.public, inv.address), replace=args.replace)
        state = "now trusted" if added else "was already trusted"
        print(f"site {inv.site_id} at {inv.address} {state}: {fingerprint(inv.public)}")
    elif args.action == "list":
        peers = store.peers()
        if not peers:
            print(f"no trusted peers yet ({store.peers_path}); add one with `gazelink keys trust INVITATION`")
        for peer in peers.values():
            print(f"{peer.site_id:<12} {fingerprint(peer.public)}  {peer.public.decode()}  {peer.address}".rstrip())
    elif args.action == "revoke":
        gone = store.revoke(args.site)
        print(f"site {gone.site_id} is no longer trusted ({fingerprint(gone.public)})")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv)
