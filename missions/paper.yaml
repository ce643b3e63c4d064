# The paper's own simulation (Yang et al. 2017, Sec. IV-B): 3 marine robots, robot 2 is the
# reference vehicle (RV), all-bidirectional triangle, 4 knots along the Table V waypoints.
name: paper
map: ../maps/paper.yaml
duration_s: 120
seed: 0
reference_speed: 2.058          # 4 knots [m/s]
vehicle_defaults: {radius: 0.3, alert_radius: 1.5, danger_radius: 0.8,
                   max_speed: 4.0, max_accel: 3.0, comm_range: 60, sensing_range: 30}
vehicles: [{id: 1}, {id: 2}, {id: 3}]
formation:
  reference: {1: [-3, 3], 2: [0, 0], 3: [-3, -3]}   # Fig. 7 (A): triangle, 3 m spacings
  topology: ["1<->2", "2<->3", "1<->3"]
  reference_vehicle: 2
controller: paper
avoidance: paper
