# Paper Fig. 5 (A): a runaway member (vehicle 4 ignores its controller for 4 s, moving at
# 0.6 m/s relative to the formation) intrudes: 4 enters the alert area of 1 only; 1 already reacts to 4 (T_4->1 exists): geometry change only, no topology change (paper Table I).
# avoidance: paper reproduces the figure (the intruder really enters the alert area); the
# tests run the same file with the default predictive mode too.
# Topology: the paper's all-bidirectional Fig. 5 graph is not certifiable with eq. (7)
# (slowest eigenvalue +0.40 1/s), so we use a directed subset with the same relations for the
# intruder: 1 reacts to 4, nobody reacts between 2 and 4 (slowest -0.66 1/s, also without 4).
name: fig5a_runaway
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
  - {t: 10, kind: runaway, vehicle: 4, velocity: [1.501, 0.223], duration_s: 4}
