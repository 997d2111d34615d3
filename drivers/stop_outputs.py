"""Put every motor output of a runtime configuration at its disarm value, from outside the runtime.

The flight-runtime unit runs it as `ExecStopPost=`: systemd runs that after the service's
processes are gone, however they went (SIGTERM, a crash, SIGKILL, the watchdog's SIGABRT, the
final SIGKILL of the whole control group that takes the deadman too), so the outputs are
stopped even where no process of the runtime was left to do it. It opens the driver the
configuration names, which sends the disarm value on open, and closes it (`MotorOutput`).
Outputs without a daemon or chip that keeps a pulse (`sim://`, `dry-run://`) need nothing.

    python -m drivers.stop_outputs --config /etc/quadrl/runtime.yaml
    python -m drivers.stop_outputs --driver 'pwm+pigpio://17,18,27,22'

It reads only the `driver` key of the configuration (the runtime validates the rest), and
ignores the URI's `calibration` (the disarm value does not depend on it). Exit status 0 when
the disarm value went out (or there was nothing to do), 1 when the driver could not be
opened (named on stderr), 2 for a configuration without a usable `driver`.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

NOTHING_TO_STOP = ("sim", "dry-run")
"""Schemes whose outputs stop with the process that drives them."""


def stop_uri(uri: str) -> str:
    """`uri` without `calibration` and, for outputs with a deadman, without one (this process
    holds the outputs for a moment only)."""
    parts = urlsplit(uri)
    query = [(k, v) for k, v in parse_qsl(parts.query, keep_blank_values=True) if k != "calibration"]
    if parts.scheme in ("pwm+pigpio", "pwm+sysfs"):
        query = [(k, v) for k, v in query if k != "deadman_ms"] + [("deadman_ms", "0")]
    return urlunsplit(parts._replace(query=urlencode(query, safe=",:/")))


def driver_of(config: Path) -> str:
    """The `driver` key of a runtime.yaml; ValueError naming the file when it has none."""
    import yaml

    try:
        data = yaml.safe_load(config.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{config}: cannot be read: {exc}") from None
    driver = data.get("driver") if isinstance(data, dict) else None
    if not isinstance(driver, str) or "://" not in driver:
        raise ValueError(f"{config}: driver {driver!r} is no driver URI")
    return driver


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drivers.stop_outputs", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--config", type=Path, metavar="RUNTIME.yaml", help="take its `driver`")
    source.add_argument("--driver", metavar="URI", help="a driver URI (drivers.registry)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, stream=sys.stderr)
    try:
        uri = args.driver or driver_of(args.config)
    except ValueError as exc:
        print(f"stop_outputs: error: {exc}", file=sys.stderr)
        return 2
    if urlsplit(uri).scheme in NOTHING_TO_STOP:
        return 0
    from drivers.registry import open_driver

    try:
        open_driver(stop_uri(uri)).close()
    except (OSError, ValueError) as exc:
        print(f"stop_outputs: {uri}: the outputs could not be set to the disarm value: {exc}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
