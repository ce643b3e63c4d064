# A tiny campaign for the docs and the tests: two Imazu situations and two random
# encounters, short runs, three methods (formca's predictive and paper policies, the ORCA
# baseline). 4 encounters x 3 methods = 12 tasks.
name: smoke
duration_s: 14                 # short runs: the targets pass at t = 8 s, the goal is not reached
encounters:
  - standard: {set: imazu, situations: [1, 5], t_ca: 8, spawn_lead_s: 6}
  - random: {count: 2, seed: 7, uos: [1, 2], speed: [0.5, 2.0], t_ca: [6, 10], spawn_lead_s: 6,
             noise: [0.0, 0.02], faults: 0.5, islands: 0.5}
methods: [predictive, paper, orca]
seeds: [0]
