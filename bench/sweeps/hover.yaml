# An 8-trial hover sweep (bench/sweep_hover.py, docs/training.md#sweeps): the bundled hover
# recipe for 40,000 steps, four seeds at the preset's and the recipe's updates per step,
# ASHA on the validation score (mean rise time over 100 validation episodes, lower is better).
#   quad sweep bench/sweeps/hover.yaml --out runs/sweep-hover
recipe: hover
options:
  steps: 40000
  checkpoint_every: 10000
search:
  seed: {grid_search: [0, 1, 2, 3]}
  updates_per_step: {grid_search: [0.25, 0.5]}
metric: score
mode: min
asha: {grace_period: 1, max_t: 4, reduction_factor: 2}
resources: {cpus: 1}
