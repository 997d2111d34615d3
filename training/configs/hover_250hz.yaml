# The bundled 250 Hz hover policy, policy/models/hover_250hz.onnx: the best.onnx of this run
# (docs/results.md); the same run as hover.yaml in seconds, at a 4 ms control period.
#   quad train --config training/configs/hover_250hz.yaml --out runs/hover250
task: hover
algo: td3
preset: fast
seed: 0
steps: 750000
control_period_s: 0.004
checkpoint_every: 125000
validate: true
