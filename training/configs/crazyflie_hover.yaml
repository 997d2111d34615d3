# The bundled Crazyflie 2.1 hover policy, policy/models/crazyflie_hover.onnx: the best.onnx of this
# run (docs/results.md#crazyflie-hover), on the nominal crazyflie21 vehicle at 100 Hz.
#   quad train --config training/configs/crazyflie_hover.yaml --out runs/cf_hover
task: hover
algo: td3
preset: fast
seed: 0
vehicle: sim/vehicles/crazyflie21.yaml          # from the checkout's root, where quad train runs
control_period_s: 0.01
steps: 300000
updates_per_step: 0.5
checkpoint_every: 25000
validate: true
until_target: true
