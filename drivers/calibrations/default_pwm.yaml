# Default PWM calibration of the thesis drone (Holybro Tekko32 ESCs, thesis §4.3.4, §5.2.1).
#
# ASSUMPTION, not a measurement: the thesis' figure 5.3 (PWM signal vs rotational speed) is
# missing from the text we have, so this is a straight line through the two numbers the
# thesis does give: 1100 us -> 100 rad/s (its Omega_min) and 2000 us -> 750 rad/s (its
# Omega_max, §6.1), sampled at the testbench's 100 us steps. Replace it with the fit of
# `quad sysid` on a real testbench run before flying.
unit: pwm_us
command: [1100, 1200, 1300, 1400, 1500, 1600, 1700, 1800, 1900, 2000]
omega_rad_s: [100.0, 172.2222, 244.4444, 316.6667, 388.8889, 461.1111, 533.3333, 605.5556, 677.7778, 750.0]
source: "assumed linear 1100 us -> 100 rad/s ... 2000 us -> 750 rad/s (thesis §6.1 range; figure 5.3 not available)"
