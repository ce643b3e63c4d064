# A quicker look at campaigns/standard.yaml (whose report docs/validation.md shows, "Campaigns:
# how safe, compared with what"): the same with `count: 200`, every other parameter unchanged. Random
# encounter i draws from its own generator seeded [seed, i], so these are exactly the
# standard campaign's first 200 random encounters (random-s1-00000 .. random-s1-00199), plus
# the 22 Imazu situations: 222 encounters x 5 methods = 1,110 tasks of 90 s.
#   formca sweep campaigns/evidence.yaml --out runs/evidence --workers 2
#   formca report runs/evidence
# Format, generators, results schema: docs/campaigns.md.
name: evidence
route_m: 120
duration_s: 90
encounters:
  - standard: {set: imazu, t_ca: 30, spawn_lead_s: 20}
  - random: {count: 200, seed: 1, uos: [1, 4], speed: [0.3, 2.0], radius: [0.3, 0.7],
             t_ca: [15, 45], spawn_lead_s: 20, noise: [0.0, 0.05], faults: 0.2, islands: 0.3,
             island_radius: [2, 6]}
methods: [predictive, paper, orca, cbf, none]
seeds: [0]
