# The paper's three robots through a canal only a single file fits (maps/canal.yaml): 3.0 m
# between the banks, 16 m long. Level 1 must switch the triangle to single file and back.
name: canal
map: ../maps/canal.yaml
duration_s: 90
seed: 0
reference_speed: 2.058          # 4 knots [m/s]
vehicles: [{id: 1}, {id: 2}, {id: 3}]
formation:
  reference: {1: [-3, 3], 2: [0, 0], 3: [-3, -3]}   # paper Fig. 7 (A)
  topology: ["1<->2", "2<->3", "1<->3"]
  reference_vehicle: 2
controller: paper
