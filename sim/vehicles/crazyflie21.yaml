# Bitcraze Crazyflie 2.1 (SPEC §13): the vehicle of the NanoBench flights in shared/data/.
# Published parameters (Foerster 2015, ETH Zurich, "System identification of the Crazyflie 2.0
# nano quadrocopter"), corrected where the five NanoBench flights disagree: the evidence and the
# commands that reproduce it are in docs/crazyflie.md.
name: crazyflie21
mass_kg: 0.027                              # take-off weight 27 g (NanoBench paper)
arm_m: 0.0325                               # 0.046 m to the centre = 0.0325 m to each axis
inertia_kgm2: [1.395e-5, 1.436e-5, 2.173e-5] # Foerster 2015
gravity_mps2: 9.81
# Our order m1..m4 = Bitcraze (M1, M3, M4, M2). The yaw response of all five flights says M1 and
# M3 spin counter-clockwise (SPEC §13 assumed clockwise): spin +1 for m1 and m2.
spin: [1, 1, -1, -1]
actuator:
  kind: thrust_poly                         # commands are the logged PWM duty 0..65535
  # Foerster's T_i = 2.130295e-11 m^2 + 1.032633e-6 m + 5.484560e-4 [N] scaled by 0.53: at the
  # logged hover duties (median 55 900, after the firmware's battery compensation, vbat ~3.43 V)
  # Foerster gives 1.84-1.94 x the weight (per flight); 0.53 = the median weight / modelled thrust
  # over all flying rows. Equivalent for the dynamics: mass and inertia x 1.89 with Foerster's map.
  thrust_poly: [2.906817e-4, 5.472955e-7, 1.129056e-11]
  torque_per_thrust_m: 0.005964552          # Q_i = k T_i, Foerster 2015
  min: 0
  max: 65535
effects: {}
