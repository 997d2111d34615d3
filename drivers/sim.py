"""`sim://`: the motor command published for the SITL simulator over Zenoh.

Every write publishes `<prefix>sitl/<body>/motors`, SPEC §9: `struct '<Q4d'`, a timestamp
[ns] then Omega_1..Omega_4 [rad/s] in SPEC §2 order; disarmed is all zeros. Speeds are
clamped to [min, max] (default 100-750 rad/s, SPEC §3), the simulator having no ESC to
calibrate. The Zenoh session is the caller's (`session=`, left open on close) or the
driver's own, opened from `zenoh_config=` or from the URI's `connect=`/`listen=` endpoints
in peer mode with multicast scouting off.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence

from drivers.interface import Unit
from wire.messages import MOTORS, motors_key


def peer_config(connect: Sequence[str] = (), listen: Sequence[str] = ()):
    """A Zenoh peer configuration with explicit endpoints and no multicast scouting."""
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("peer"))
    config.insert_json5("scouting/multicast/enabled", "false")
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    return config


class SimBackend:
    """Publishes each tick's rotor speeds for the SITL process."""

    unit = Unit.RAD_S
    disarm_value = 0.0

    def __init__(self, body: str, session=None, zenoh_config=None, key_prefix: str = "",
                 clock: Callable[[], int] = time.monotonic_ns):
        import zenoh

        try:
            self.key = motors_key(body, key_prefix)
        except ValueError as exc:
            raise ValueError(f"sim://: {exc}") from None
        self.description = f"sim: Zenoh {self.key}"
        self._own_session = session is None
        self.session = session if session is not None else zenoh.open(zenoh_config or peer_config())
        self._publisher = self.session.declare_publisher(
            self.key, congestion_control=zenoh.CongestionControl.DROP, express=True)
        self._clock = clock
        self._buffer = bytearray(MOTORS.size)
        self._pack = MOTORS.pack_into

    def output(self, commands: Sequence[float]) -> None:
        buffer = self._buffer
        self._pack(buffer, 0, self._clock(), commands[0], commands[1], commands[2], commands[3])
        self._publisher.put(bytes(buffer))

    def rotor_speeds(self) -> None:
        return None

    def close(self) -> None:
        publisher, self._publisher = self._publisher, None
        if publisher is None:
            return
        publisher.undeclare()
        if self._own_session:
            self.session.close()
