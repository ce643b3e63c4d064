# Point vehicles against Otter vessels on the same encounters (docs/validation.md, "The
# vessel model"): 12 encounters x 2 methods x 2 models, 40 s each. About 2 min on one core.
name: models-smoke
duration_s: 40
route_m: 80
models: [point, otter]
encounters:
  - standard: {set: imazu, situations: [1, 5, 9, 13], t_ca: 20, spawn_lead_s: 10}
  - random: {count: 8, seed: 7, uos: [1, 3], speed: [0.5, 2.0], t_ca: [15, 25], spawn_lead_s: 10,
             noise: [0.0, 0.02], islands: 0.3}
methods: [predictive, orca]
seeds: [0]
