# The thesis drone's component inertia model (thesis §5.2.1, fig. 5.4; SPEC §3).
# Its table 5.1 is missing: SPEC §3 places the corner assemblies 0.27 m from the x and
# y axes, which reproduces the thesis' Ixx = Iyy = 0.054098 kg m^2 (resolved). The same
# components give Izz = 0.105621, 1.5 % above the thesis' 0.104037: see docs/sysid.md.
# Positions in the body frame (FRD), motors in the PX4 order of SPEC §2.
name: thesis-quad
reference_inertia_kgm2: [0.054098, 0.054098, 0.104037]
reference_source: thesis §5.2.1
components:
  - name: centre pad
    kind: cylinder               # solid, axis z (thesis eq. 5.8)
    mass_kg: 1.545
    radius_m: 0.085
    length_m: 0.10
  - name: motor assembly         # motor mount, motor, rotor, ESC, bolts and nuts
    kind: point
    mass_kg: 0.130               # each
    positions_m: [[0.17, 0.17, 0], [-0.17, -0.17, 0], [0.17, -0.17, 0], [-0.17, 0.17, 0]]
  - name: corner assembly        # plexiglass corners, legs, bolts and nuts
    kind: point
    mass_kg: 0.120               # each
    positions_m: [[0.27, 0.27, 0], [-0.27, -0.27, 0], [0.27, -0.27, 0], [-0.27, 0.27, 0]]
