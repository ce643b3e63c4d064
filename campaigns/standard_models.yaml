# The standard campaign (campaigns/standard.yaml) flown by point vehicles and by Otter
# vessels: the same 22 Imazu situations and 1,000 seeded random encounters, every method,
# `models: [point, otter]` (task ids `<encounter>.<method>.<model>.s0`). 10,220 tasks of 90 s
# (97.9 s for the vessels: twice their ramp lag, docs/campaigns.md "Vessel models"). It gives
# the point-against-Otter table of docs/validation.md ("The vessel model").
#   formca sweep campaigns/standard_models.yaml --out runs/standard_models --workers 2   # about 1.5 h
#   formca report runs/standard_models
name: standard-models
route_m: 120
duration_s: 90
models: [point, otter]
encounters:
  - standard: {set: imazu, t_ca: 30, spawn_lead_s: 20}
  - random: {count: 1000, seed: 1, uos: [1, 4], speed: [0.3, 2.0], radius: [0.3, 0.7],
             t_ca: [15, 45], spawn_lead_s: 20, noise: [0.0, 0.05], faults: 0.2, islands: 0.3,
             island_radius: [2, 6]}
methods: [predictive, paper, orca, cbf, none]
seeds: [0]
