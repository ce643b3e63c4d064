# The standard campaign: the 22 Imazu (1987) situations and 1,000 seeded random encounters,
# flown by every avoidance method, on the paper's fleet in open water (120 m straight route,
# 90 s runs). 1,022 encounters x 5 methods = 5,110 tasks. Methods: formca's `predictive` and
# `paper` policies, the `orca` and `cbf` baselines, and `none` (formation keeping only, the
# control group). campaigns/evidence.yaml is its first 200 random encounters (docs/validation.md).
#   formca sweep campaigns/standard.yaml --out runs/standard            # LocalCluster
#   formca sweep campaigns/standard.yaml --out runs/standard --scheduler tcp://HOST:8786
# Format, generators, results schema: docs/campaigns.md.
name: standard
route_m: 120
duration_s: 90
encounters:
  - standard: {set: imazu, t_ca: 30, spawn_lead_s: 20}
  - random: {count: 1000, seed: 1, uos: [1, 4], speed: [0.3, 2.0], radius: [0.3, 0.7],
             t_ca: [15, 45], spawn_lead_s: 20, noise: [0.0, 0.05], faults: 0.2, islands: 0.3,
             island_radius: [2, 6]}
methods: [predictive, paper, orca, cbf, none]
seeds: [0]
