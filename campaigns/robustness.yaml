# The robustness campaign: how the avoidance methods hold up against a current, delayed
# messages, lost messages and harder traffic, one axis at a time, on the paper's fleet in open
# water (120 m straight route, 90 s runs). Every vehicle has water drag 0.1 /s (without drag a
# uniform current only carries the point-mass vehicles along).
#
# One block per axis, so `formca report` plots each axis on its own (a row enters an axis when
# it draws that axis and no other disturbance):
#   current  speed 0-1.0 m/s (about half the reference speed 2.058 m/s), uniform direction
#   delay    constant message latency 0-1.0 s. `formca check missions/paper.yaml` gives the
#            paper controller's linear delay margin as 0 steps (one 60 Hz step of delay on the
#            neighbours' states already destabilises the small-signal loop; the reference
#            governor bounds what follows), so the whole range lies beyond the margin: it
#            measures what the saturated loop and the avoidance make of it.
#   loss     Bernoulli loss per message 0-0.8
#   traffic  no disturbance: 1-8 UOs up to 3.1 m/s (about 1.5x the reference speed), sensor
#            noise up to 0.15 m, islands in 60 % of the encounters
# The disturbance blocks are the standard campaign's random traffic without faults (1-4 UOs,
# 0.3-2.0 m/s, noise up to 0.05 m, islands in 30 %), plus 5 copies of each Imazu situation with
# their own draws. Per disturbance axis 110 Imazu + 1,000 random encounters, 1,000 traffic
# encounters: 4,330 encounters x 4 methods = 17,320 tasks. Runtime estimate: about 1.4 s per
# task on one core (docs/performance.md: evidence campaign medians 0.75-2.0 s for these
# methods; the disturbance models' own cost not included), i.e. about 6.7 core-hours: 3.4 h on
# 2 workers, 25 min on 16.
#   formca sweep campaigns/robustness.yaml --out runs/robustness
#   formca report runs/robustness
# Format, generators, results schema, the report's robustness tables: docs/campaigns.md.
name: robustness
route_m: 120
duration_s: 90
vehicle_defaults: {water_drag_per_s: 0.1}
encounters:
  # ---------------------------------------------------------------- current
  - standard: {set: imazu, t_ca: 30, spawn_lead_s: 20, label: current, repeat: 5, seed: 21,
               current: [0.0, 1.0]}
  - random: {count: 1000, seed: 21, uos: [1, 4], speed: [0.3, 2.0], radius: [0.3, 0.7],
             t_ca: [15, 45], spawn_lead_s: 20, noise: [0.0, 0.05], islands: 0.3,
             island_radius: [2, 6], current: [0.0, 1.0]}
  # ---------------------------------------------------------------- delay
  - standard: {set: imazu, t_ca: 30, spawn_lead_s: 20, label: delay, repeat: 5, seed: 22,
               delay_s: [0.0, 1.0]}
  - random: {count: 1000, seed: 22, uos: [1, 4], speed: [0.3, 2.0], radius: [0.3, 0.7],
             t_ca: [15, 45], spawn_lead_s: 20, noise: [0.0, 0.05], islands: 0.3,
             island_radius: [2, 6], delay_s: [0.0, 1.0]}
  # ---------------------------------------------------------------- loss
  - standard: {set: imazu, t_ca: 30, spawn_lead_s: 20, label: loss, repeat: 5, seed: 23,
               loss: [0.0, 0.8]}
  - random: {count: 1000, seed: 23, uos: [1, 4], speed: [0.3, 2.0], radius: [0.3, 0.7],
             t_ca: [15, 45], spawn_lead_s: 20, noise: [0.0, 0.05], islands: 0.3,
             island_radius: [2, 6], loss: [0.0, 0.8]}
  # ---------------------------------------------------------------- traffic
  - random: {count: 1000, seed: 24, uos: [1, 8], speed: [0.3, 3.1], radius: [0.3, 0.7],
             t_ca: [15, 45], spawn_lead_s: 20, noise: [0.0, 0.15], islands: 0.6,
             island_radius: [2, 6]}
methods: [predictive, orca, cbf, none]
seeds: [0]
