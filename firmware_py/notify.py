"""sd_notify without libsystemd: tell systemd the runtime is ready, alive and stopping.

systemd's `Type=notify` services report their state as short text datagrams
(`READY=1`, `WATCHDOG=1`, `STATUS=...`, `STOPPING=1`) on the AF_UNIX datagram socket named in
`NOTIFY_SOCKET` (a path, or an abstract-namespace name when it starts with `@`); see
sd_notify(3). With `WatchdogSec=` set, systemd exports `WATCHDOG_USEC` (and `WATCHDOG_PID`)
and kills the service when no `WATCHDOG=1` arrives within that time: the loop pings at half
the interval, so a stale or hung loop is restarted. Outside systemd every call is a no-op.
Standard library only; a failed send is reported by the return value, never raised.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Mapping


def socket_address(env: Mapping[str, str] | None = None) -> str | None:
    """The notification socket's address (abstract names with a leading NUL), None when unset."""
    env = os.environ if env is None else env
    address = env.get("NOTIFY_SOCKET", "")
    if not address:
        return None
    if address.startswith("@"):
        return "\0" + address[1:]
    if not address.startswith("/"):
        raise ValueError(f"NOTIFY_SOCKET={address!r}: expected an absolute path or an @abstract name "
                         "(other socket kinds, e.g. vsock, are not supported)")
    return address


def notify(message: str, env: Mapping[str, str] | None = None) -> bool:
    """Send one sd_notify message; True when it was delivered, False when unset or unreachable."""
    address = socket_address(env)
    if address is None:
        return False
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
            sock.sendto(message.encode("utf-8"), address)
    except OSError:              # systemd gone or the socket removed: nothing to tell
        return False
    return True


def ready(env: Mapping[str, str] | None = None) -> bool:
    """Start-up is complete: systemd moves the unit to 'active'."""
    return notify("READY=1", env)


def watchdog(env: Mapping[str, str] | None = None) -> bool:
    """The loop is alive: resets systemd's watchdog timer."""
    return notify("WATCHDOG=1", env)


def status(text: str, env: Mapping[str, str] | None = None) -> bool:
    """One line shown by `systemctl status` (newlines would end the message, so they become spaces)."""
    return notify("STATUS=" + " ".join(text.splitlines()), env)


def stopping(env: Mapping[str, str] | None = None) -> bool:
    """Shutdown has begun: systemd stops expecting watchdog pings."""
    return notify("STOPPING=1", env)


def watchdog_interval_s(env: Mapping[str, str] | None = None, pid: int | None = None) -> float | None:
    """systemd's watchdog timeout for this process [s], or None when there is none for us.

    `WATCHDOG_PID`, when set, names the process the watchdog is meant for; another process
    (a child that inherited the environment) gets None.
    """
    env = os.environ if env is None else env
    usec = env.get("WATCHDOG_USEC", "")
    if not usec:
        return None
    owner = env.get("WATCHDOG_PID", "")
    if owner:
        try:
            if int(owner) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            raise ValueError(f"WATCHDOG_PID={owner!r}: expected a process id") from None
    try:
        interval_us = int(usec)
    except ValueError:
        raise ValueError(f"WATCHDOG_USEC={usec!r}: expected a whole number of microseconds") from None
    if interval_us <= 0:
        raise ValueError(f"WATCHDOG_USEC={usec!r}: expected a positive number of microseconds")
    return interval_us / 1e6


class WatchdogPinger:
    """Pings systemd's watchdog at half its interval when `ping_if_due(now)` is called each tick.

    Does nothing when systemd set no watchdog for this process. `now` is time.monotonic().
    """

    def __init__(self, env: Mapping[str, str] | None = None, clock=time.monotonic):
        interval = watchdog_interval_s(env)
        self.period_s = None if interval is None else interval / 2
        self._env = env
        self._next = clock()
        self.pings = 0

    def ping_if_due(self, now: float) -> bool:
        if self.period_s is None or now < self._next:
            return False
        self._next = now + self.period_s
        if watchdog(self._env):
            self.pings += 1
            return True
        return False
