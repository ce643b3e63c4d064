# RV breakdown (issue 5 item 7): the RV (2) breaks down at t = 15 s, coasts to rest and stays
# as an obstacle; it is discarded, an NRV takes over the RV role and the mission continues.
# The rebuilt topology (1<->3) is not certifiable with eq. (7), so Level 2 falls back to a
# spanning tree from the new RV (logged). A UO then crosses from the left at 1.0 m/s, aimed
# at the new RV 1 at t = 35 s (after the handover 1 is the formation's origin on the
# reference point, x = 69.97 m, y = 0; aiming at 1's old slot (y = 3) missed it by 3.1 m).
name: rv_breakdown
map: ../../maps/scenarios/open.yaml
duration_s: 80
seed: 0
reference_speed: 2.058
vehicles: [{id: 1}, {id: 2}, {id: 3}]
formation:
  reference: {1: [-3, 3], 2: [0, 0], 3: [-3, -3]}
  topology: ["1<->2", "2<->3", "1<->3"]
  reference_vehicle: 2
uos:
  - {id: 101, t_spawn: 10, position: [69.97, 25], velocity: [0, -1.0], radius: 0.5}
faults:
  - {t: 15, kind: breakdown, vehicle: 2}
