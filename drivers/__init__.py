"""Motor drivers behind one interface: PWM (pigpio, sysfs, PCA9685), DShot through an
RP2040 bridge, the SITL simulator, and a dry run.

    from drivers import open_driver
    with open_driver("pwm+pigpio://17,18,27,22?rate=400", calibration="motor_calibration.yaml") as motors:
        motors.arm()
        motors.write([420.0, 420.0, 420.0, 420.0])      # rad/s, SPEC §2 motor order

`open_driver` picks the back-end from the URI table in `drivers.registry`; the shared
behaviour (calibration, clamping, NaN, arming, motor order, safe exit) is
`drivers.output.MotorOutput`; the interface the runtime codes against is
`drivers.interface.MotorDriver`.
"""

from drivers.calibration import Calibration, default_calibration, load_calibration
from drivers.interface import ArmState, MotorDriver, Unit
from drivers.output import DriverClosedError, MotorOutput
from drivers.registry import DRIVERS, open_driver

__all__ = ["ArmState", "Calibration", "DRIVERS", "DriverClosedError", "MotorDriver",
           "MotorOutput", "Unit", "default_calibration", "load_calibration", "open_driver"]
