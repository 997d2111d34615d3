# The bundled hover policy, policy/models/hover.onnx: the best.onnx of this run (docs/results.md#hover).
#   quad train --config training/configs/hover.yaml --out runs/hover
task: hover
algo: td3
preset: fast
seed: 0
steps: 150000
updates_per_step: 0.5
checkpoint_every: 25000
validate: true
