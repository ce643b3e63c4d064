# The UO crossing in a disturbed world: a 0.3 m/s cross current (the vehicles feel it through
# a water drag of 0.1 /s), a 0.5 N wind with 0.5 N gusts, a radio with 0.1 s latency, up to
# 0.05 s jitter, 20 % loss and Gilbert-Elliott bursts, and a piece of debris carried by the
# current across the route. Leader-follower topology: its delay margin is unbounded
# (`formca check`). Default predictive avoidance.
name: uo_crossing_disturbed
map: ../../maps/scenarios/open.yaml
duration_s: 75
seed: 0
reference_speed: 2.058
vehicle_defaults: {water_drag_per_s: 0.1, mass_kg: 10.0}
vehicles: [{id: 1}, {id: 2}, {id: 3}]
formation:
  reference: {1: [-3, 3], 2: [0, 0], 3: [-3, -3]}
  topology: ["2->1", "2->3"]
  reference_vehicle: 2
uos:
  - {id: 101, t_spawn: 0, position: [41.16, -30], velocity: [0, 1.5], radius: 0.5}
  - {id: 102, t_spawn: 0, position: [75.0, -12.0], velocity: [0, 0], radius: 0.5, drifting: true}
environment:
  current: {velocity: [0.0, 0.3]}
  wind: {force_n: [0.5, 0.0], gust_sigma_n: 0.5, gust_tau_s: 5.0}
comms:
  delay_s: 0.1
  jitter: {kind: uniform, width_s: 0.05}
  loss: 0.2
  burst: {p_good_bad: 0.02, p_bad_good: 0.3, loss_bad: 0.8}
  timeout_s: 2.0
