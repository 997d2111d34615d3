# Bitcraze Crazyflie 2.1 (SPEC §13): the vehicle of the NanoBench flights in shared/data/.
# Published parameters: Foerster 2015 (ETH Zurich, "System identification of the
# Crazyflie 2.0 nano quadrocopter"); a starting point for system identification.
name: crazyflie21
mass_kg: 0.027                              # take-off weight 27 g (NanoBench paper); markers add ~1 g
arm_m: 0.0325                               # 0.046 m to the centre = 0.0325 m to each axis
inertia_kgm2: [1.395e-5, 1.436e-5, 2.173e-5] # Foerster 2015
gravity_mps2: 9.81
# Our order m1..m4 = Bitcraze (M1, M3, M4, M2); M1 and M3 spin clockwise.
spin: [-1, -1, 1, 1]
actuator:
  kind: thrust_poly                         # commands are PWM 0..65535
  thrust_poly: [5.484560e-4, 1.032633e-6, 2.130295e-11]  # T_i = c0 + c1 m + c2 m^2 [N], Foerster 2015
  torque_per_thrust_m: 0.005964552          # Q_i = k T_i, Foerster 2015
  min: 0
  max: 65535
effects: {}
