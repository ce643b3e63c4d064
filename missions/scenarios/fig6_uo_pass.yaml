# Paper Fig. 6 (A)-(D): a UO (velocity unknown to the vehicles) passes through the formation:
# (A) it is in vehicle 2's alert area, (B) in the 2-fold overlap of 1 and 2, (C) in 1's only,
# (D) it has left every alert area; Table IV lists the local representations. It moves at
# 1.49 m/s (0.6 m/s relative to the formation). With the paper's rule (avoidance: paper) it
# reaches the danger areas of 2 and 1 (the tests show it); the default predictive mode adds
# T_4->2, then T_4->1 ahead of time and keeps it out.
# Triangle 1<->2, 2<->3, 1<->3 as in the paper, 2.83 m spacings so that the alert areas of
# 1 and 2 overlap.
name: fig6_uo_pass
map: ../../maps/scenarios/open_long.yaml
duration_s: 150             # arrival at 78 s; the triangle settles slowly (slowest mode -0.096 1/s)
seed: 0
reference_speed: 2.058
vehicles: [{id: 1}, {id: 2}, {id: 3}]
formation:
  reference: {1: [-2, 2], 2: [0, 0], 3: [-2, -2]}
  topology: ["1<->2", "2<->3", "1<->3"]
  reference_vehicle: 2
avoidance: predictive      # the paper rule lets this UO into the danger areas (tests show it)
uos:
  - {id: 4, t_spawn: 5, position: [20.79, -2.44], velocity: [1.483, 0.172], radius: 0.5}
