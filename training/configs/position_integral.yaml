# The integral-input alternative of docs/results.md (not bundled): position.yaml with the
# position-error integral in the observation, seed 2 and a softer trim.
#   quad train --config training/configs/position_integral.yaml --out runs/position-int
task: position
reward: type2
preset: fast
seed: 2
steps: 500000
layout: relative+int_err
integral_radius_m: 0.5
integral_limit_m_s: 0.3
runtime_estimator: true
shaping_m: 10.0
caps_temporal: 0.1
delta_limit_m: 0.5
target_z_m: [-2.7, -0.3]
trim: [0.12, 2.0]
trim_radius_m: 0.5
checkpoint_every: 50000
validate: true
