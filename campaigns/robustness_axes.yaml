# The three disturbance blocks of campaigns/robustness.yaml at 1,000 random encounters plus
# each Imazu situation once, for predictive and orca (6,132 runs, about 110 min on 2 idle
# cores): the P(danger entry) comparison of docs/validation.md, "Robustness".
name: robustness_axes
route_m: 120
duration_s: 90
vehicle_defaults: {water_drag_per_s: 0.1}
encounters:
  # ---------------------------------------------------------------- current
  - standard: {set: imazu, t_ca: 30, spawn_lead_s: 20, label: current, repeat: 1, seed: 21,
               current: [0.0, 1.0]}
  - random: {count: 1000, seed: 21, uos: [1, 4], speed: [0.3, 2.0], radius: [0.3, 0.7],
             t_ca: [15, 45], spawn_lead_s: 20, noise: [0.0, 0.05], islands: 0.3,
             island_radius: [2, 6], current: [0.0, 1.0]}
  # ---------------------------------------------------------------- delay
  - standard: {set: imazu, t_ca: 30, spawn_lead_s: 20, label: delay, repeat: 1, seed: 22,
               delay_s: [0.0, 1.0]}
  - random: {count: 1000, seed: 22, uos: [1, 4], speed: [0.3, 2.0], radius: [0.3, 0.7],
             t_ca: [15, 45], spawn_lead_s: 20, noise: [0.0, 0.05], islands: 0.3,
             island_radius: [2, 6], delay_s: [0.0, 1.0]}
  # ---------------------------------------------------------------- loss
  - standard: {set: imazu, t_ca: 30, spawn_lead_s: 20, label: loss, repeat: 1, seed: 23,
               loss: [0.0, 0.8]}
  - random: {count: 1000, seed: 23, uos: [1, 4], speed: [0.3, 2.0], radius: [0.3, 0.7],
             t_ca: [15, 45], spawn_lead_s: 20, noise: [0.0, 0.05], islands: 0.3,
             island_radius: [2, 6], loss: [0.0, 0.8]}
  # ---------------------------------------------------------------- traffic
methods: [predictive, orca]
seeds: [0]
