# The paper's mission (missions/paper.yaml) flown by three Otter USVs on the doubled paper
# map: the triangle's offsets doubled (6 m), the Otter's hull and zones, the paper's
# reference speed (4 knots). The hull's limits (top speed 3.09 m/s, 1.56 m/s^2) apply.
name: paper_otter
map: ../maps/paper_x2.yaml
duration_s: 320
seed: 0
reference_speed: 2.058          # 4 knots [m/s]
vehicle_defaults: {model: otter, radius: 1.14, alert_radius: 3.0, danger_radius: 1.6,
                   comm_range: 120, sensing_range: 60}
vehicles: [{id: 1}, {id: 2}, {id: 3}]
formation:
  reference: {1: [-6, 6], 2: [0, 0], 3: [-6, -6]}   # the paper's triangle, doubled
  topology: ["1<->2", "2<->3", "1<->3"]
  reference_vehicle: 2
controller: paper
avoidance: paper
