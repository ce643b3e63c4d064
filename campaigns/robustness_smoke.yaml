# campaigns/robustness.yaml in miniature, for the docs and the tests: per axis (current,
# delay, loss) one Imazu situation and four random encounters, plus five traffic encounters;
# short runs, two methods. 20 encounters x 2 methods = 40 tasks of 14 s.
#   formca sweep campaigns/robustness_smoke.yaml --out runs/robustness_smoke
name: robustness_smoke
duration_s: 14                 # short runs: the targets pass at t = 6-10 s
vehicle_defaults: {water_drag_per_s: 0.1}
encounters:
  - standard: {set: imazu, situations: [1], t_ca: 8, spawn_lead_s: 6, label: current, seed: 1,
               current: [0.0, 1.0]}
  - random: {count: 4, seed: 1, uos: [1, 2], speed: [0.5, 2.0], t_ca: [6, 10], spawn_lead_s: 6,
             current: [0.0, 1.0]}
  - standard: {set: imazu, situations: [1], t_ca: 8, spawn_lead_s: 6, label: delay, seed: 2,
               delay_s: [0.0, 1.0]}
  - random: {count: 4, seed: 2, uos: [1, 2], speed: [0.5, 2.0], t_ca: [6, 10], spawn_lead_s: 6,
             delay_s: [0.0, 1.0]}
  - standard: {set: imazu, situations: [1], t_ca: 8, spawn_lead_s: 6, label: loss, seed: 3,
               loss: [0.0, 0.8]}
  - random: {count: 4, seed: 3, uos: [1, 2], speed: [0.5, 2.0], t_ca: [6, 10], spawn_lead_s: 6,
             loss: [0.0, 0.8]}
  - random: {count: 5, seed: 4, uos: [1, 8], speed: [0.5, 3.1], t_ca: [6, 10], spawn_lead_s: 6,
             noise: [0.0, 0.15], islands: 0.6}
methods: [predictive, orca]
seeds: [0]
