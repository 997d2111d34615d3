# Default DShot calibration of the thesis drone: the PWM default (default_pwm.yaml, itself
# an ASSUMED straight line 1100 us -> 100 rad/s ... 2000 us -> 750 rad/s, not a measurement)
# carried over to DShot values with Betaflight's PWM->DShot scaling
# (dshotConvertFromExternal: 1001..2000 us -> 48..2047, rounded). Replace it with a
# testbench fit made over DShot before flying.
unit: dshot_throttle
command: [246, 446, 646, 846, 1046, 1247, 1447, 1647, 1847, 2047]
omega_rad_s: [100.0, 172.2222, 244.4444, 316.6667, 388.8889, 461.1111, 533.3333, 605.5556, 677.7778, 750.0]
source: "default_pwm.yaml through Betaflight's PWM->DShot scaling (assumed, not measured)"
