# The position recipe at 250 Hz: position.yaml at a 4 ms control period, with as many
# seconds of flight (5·10⁵ steps at 20 ms = 2.5·10⁶ steps at 4 ms = 10,000 s); `quad train`
# scales gamma (the same 2 s horizon) and the updates per step (the same 1.25·10⁵ gradient
# updates) with the period. Checkpoints every 1,000 s of flight, as position.yaml's.
# Not bundled: at this budget it does not fly the evaluation trajectories yet
# (docs/results.md#position-at-250-hz).
#   quad train --config training/configs/position_250hz.yaml --out runs/position250
task: position
reward: type2
algo: td3
preset: fast
seed: 3
steps: 2500000
control_period_s: 0.004
layout: relative
runtime_estimator: true
shaping_m: 10.0
caps_temporal: 0.1
delta_limit_m: 0.5
target_z_m: [-2.7, -0.3]
trim: [0.4, 2.0]
trim_radius_m: 0.5
checkpoint_every: 250000
validate: true
