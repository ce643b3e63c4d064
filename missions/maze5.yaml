# Five vehicles through the maze (maps/maze.yaml, no via points: OMPL finds the way around the
# staggered walls). Arrow-head formation led by vehicle 3: a leader-follower tree plus a
# cross-link between the two inner wing vehicles. `formca check` certifies it (slowest
# eigenvalue -0.41 +- 1.05j); bidirectional leader links would not be stable here.
name: maze5
map: ../maps/maze.yaml
duration_s: 150
seed: 0
reference_speed: 2.058          # 4 knots [m/s], as in the paper
vehicles: [{id: 1}, {id: 2}, {id: 3}, {id: 4}, {id: 5}]
formation:
  reference: {1: [-6, 6], 2: [-3, 3], 3: [0, 0], 4: [-3, -3], 5: [-6, -6]}
  topology: ["3->2", "3->4", "2->1", "4->5", "2<->4"]
  reference_vehicle: 3
controller: paper
