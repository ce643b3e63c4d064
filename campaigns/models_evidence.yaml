# Point vehicles against Otter vessels over the evidence campaign's first encounters
# (docs/validation.md, "The vessel model"): the 22 Imazu situations and the first 100 random
# encounters of campaigns/standard.yaml (random-s1-00000 .. random-s1-00099), every method,
# `models: [point, otter]`: 122 encounters x 5 methods x 2 models = 1,220 tasks of 90 s
# (97.9 s for the vessels: their ramp lag, docs/campaigns.md "Vessel models").
#   formca sweep campaigns/models_evidence.yaml --out runs/models --workers 2   # about 30 min
#   formca report runs/models
name: models-evidence
route_m: 120
duration_s: 90
models: [point, otter]
encounters:
  - standard: {set: imazu, t_ca: 30, spawn_lead_s: 20}
  - random: {count: 100, seed: 1, uos: [1, 4], speed: [0.3, 2.0], radius: [0.3, 0.7],
             t_ca: [15, 45], spawn_lead_s: 20, noise: [0.0, 0.05], faults: 0.2, islands: 0.3,
             island_radius: [2, 6]}
methods: [predictive, paper, orca, cbf, none]
seeds: [0]
