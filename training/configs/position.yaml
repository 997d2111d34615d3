# The bundled position policy, policy/models/position.onnx: the best.onnx of this run
# (docs/results.md#position), flown with the set-point trim recorded here.
#   quad train --config training/configs/position.yaml --out runs/position
task: position
reward: type2
algo: td3
preset: fast
seed: 3
steps: 500000
layout: relative
runtime_estimator: true
shaping_m: 10.0
caps_temporal: 0.1
delta_limit_m: 0.5
target_z_m: [-2.7, -0.3]
trim: [0.4, 2.0]
trim_radius_m: 0.5
checkpoint_every: 50000
validate: true
