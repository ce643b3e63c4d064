# Paper Fig. 5 (C): a runaway member (vehicle 4 ignores its controller for 5 s, moving at
# 0.6 m/s relative to the formation) intrudes: 4 heads for the 2-fold overlap of the alert areas of 1 and 2 (2.4 m apart): 1 reacts through T_4->1, T_4->2 is added; 4's desired position is the mean of both candidates (paper Table III).
# avoidance: paper reproduces the figure (the intruder really enters the alert area); the
# tests run the same file with the default predictive mode too.
# Topology: the paper's all-bidirectional Fig. 5 graph is not certifiable with eq. (7)
# (slowest eigenvalue +0.40 1/s), so we use a directed subset with the same relations for the
# intruder: 1 reacts to 4, nobody reacts between 2 and 4 (slowest -0.66 1/s, also without 4).
name: fig5c_runaway
map: ../../maps/scenarios/open.yaml
duration_s: 75
seed: 0
reference_speed: 2.058
vehicles: [{id: 1}, {id: 2}, {id: 3}, {id: 4}]
formation:
  reference: {1: [0, 2.4], 2: [0, 0], 3: [-3, 1.2], 4: [3, 1.2]}   # diamond, 4 in front
  topology: ["2->1", "2->3", "3->1", "3->4", "4->1"]
  reference_vehicle: 2
avoidance: paper
faults:
  - {t: 10, kind: runaway, vehicle: 4, velocity: [1.458, 0.0], duration_s: 5}
