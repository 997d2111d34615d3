"""Make the keys that secure the links (SPEC §15 v2): Zenoh's mutual TLS and MAVLink signing.

  init     a certificate authority and one certificate + key per peer: DIR/ca.pem, DIR/ca.key,
           DIR/<name>.pem, DIR/<name>.key (the common name is the peer name, which
           runtime.yaml's zenoh.allow lists)
  mavlink  a 32-byte MAVLink 2 signing key FILE (runtime.yaml's mavlink.signing_key) and
           beside it FILE's name with .passphrase, the passphrase it is derived from (what
           MAVProxy's `signing key PASSPHRASE` takes)

Private keys are written readable by their owner only (0600). Existing files are not
replaced unless --force is given. Copy to each machine only its own certificate and key and
ca.pem; ca.key stays with whoever adds peers.

example:
  quad keys init --out keys --names drone,ground,mocap
  quad keys mavlink --out keys/mavlink.key
"""

from __future__ import annotations

import argparse

from tools.keys import make_certificates, make_mavlink_key

DEFAULT_NAMES = "drone,ground,mocap"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", choices=("init", "mavlink"), metavar="ACTION",
                        help="init (CA and peer certificates) or mavlink (a signing key)")
    parser.add_argument("--out", required=True, metavar="PATH",
                        help="init: the folder to write into; mavlink: the key file")
    parser.add_argument("--names", default=DEFAULT_NAMES, metavar="A,B,…",
                        help=f"init: the peers, comma-separated (default: {DEFAULT_NAMES})")
    parser.add_argument("--force", action="store_true", help="replace existing files")


def run(args: argparse.Namespace) -> int:
    if args.action == "init":
        names = [n.strip() for n in args.names.split(",") if n.strip()]
        written = make_certificates(args.out, names, force=args.force)
    else:
        if args.names != DEFAULT_NAMES:
            raise ValueError("--names belongs to 'quad keys init'")
        written = make_mavlink_key(args.out, force=args.force)
    for path in written:
        print(path)
    return 0
