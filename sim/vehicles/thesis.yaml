# The thesis drone (SPEC §3; thesis §5.2.1 and §6.1).
name: thesis-quad
mass_kg: 2.545                              # thesis §5.2.1
arm_m: 0.170                                # rotor to body x and y axes, thesis §5.2.1
inertia_kgm2: [0.054098, 0.054098, 0.104037] # Ixx, Iyy, Izz, thesis §5.2.1
gravity_mps2: 9.81
spin: [1, 1, -1, -1]                        # PX4 quad x: 1, 2 counter-clockwise seen from above
actuator:
  kind: rad_s
  thrust_coeff: 1.804e-5                    # ct [N/(rad/s)^2], thesis eq. 5.1-5.7
  torque_coeff: 4.907e-8                    # ctau [N m/(rad/s)^2], thesis eq. 5.1-5.7
  min: 100                                  # rad/s, thesis §6.1
  max: 750                                  # rad/s, thesis §6.1
effects: {}
