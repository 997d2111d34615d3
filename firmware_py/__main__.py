"""flight-runtime: fly the drone (or its SITL twin) from one runtime.yaml.

Loads and validates the configuration (an error names the file, the key and the value, and
the exit status is 2), builds the runtime (policy or `pid`, Zenoh, driver, supervisor, log,
MAVLink), tells systemd READY=1 and ticks until SIGTERM or SIGINT, which put the motors to
the disarm value, close the log and exit 0. A fault of the running system — the driver
stalled or failed in flight, or its hardware cannot be reached at start — exits 3, which
systemd restarts (2 it does not).

example:
  flight-runtime --config firmware_py/configs/sitl.yaml
  python -m firmware_py --config /etc/quadrl/runtime.yaml
"""

from __future__ import annotations

import argparse
import logging
import sys


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flight-runtime", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", required=True, metavar="RUNTIME.yaml",
                        help="the runtime configuration (SPEC §15); relative paths in it are taken "
                             "from its folder")
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                        help="what goes to stderr (the journal under systemd); default INFO")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    from drivers.interface import DriverFault
    from firmware_py.runtime import EXIT_CONFIG_ERROR, EXIT_FAULT, RuntimeFault, run_config

    try:
        return run_config(args.config)
    except (RuntimeFault, DriverFault) as exc:
        print(f"flight-runtime: fault: {exc}", file=sys.stderr)
        return EXIT_FAULT
    except (ValueError, OSError) as exc:          # ConfigError is a ValueError: key and file named
        print(f"flight-runtime: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG_ERROR


if __name__ == "__main__":
    sys.exit(main())
