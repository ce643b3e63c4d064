# What an Otter run costs against a point run (docs/performance.md, "Campaign throughput"):
# random encounters 0-39 of the standard campaign x predictive, orca, cbf x both models,
# interleaved in one sweep (240 runs, about 3 minutes on 2 cores). The results' loop us per
# control step and task wall times, grouped by model, give the ratios.
#   formca sweep campaigns/models_cost.yaml --out runs/models_cost --workers 2
name: models-cost
route_m: 120
duration_s: 90
models: [point, otter]
encounters:
  - random: {count: 40, seed: 1, uos: [1, 4], speed: [0.3, 2.0], radius: [0.3, 0.7],
             t_ca: [15, 45], spawn_lead_s: 20, noise: [0.0, 0.05], faults: 0.2, islands: 0.3,
             island_radius: [2, 6]}
methods: [predictive, orca, cbf]
seeds: [0]
