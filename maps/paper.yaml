# Reconstruction of the map of Yang, Naeem, Fei & Tu (2017), Sec. IV-B / Figs. 7-8.
# Start, via and goal are Table V; the obstacles are ours (the paper does not give them):
# see maps/README.md for how they were placed.
name: paper
bounds: [0, 0, 90, 90]
start: [6, 6]
via: [[22, 45], [45, 80], [81, 80], [81, 24]]     # Table V interior waypoints
goal: [56, 6]
obstacles:
  # passage 1 on leg (22,45)->(45,80): 6.4 m gap between two walls, 12.5 m long
  # (s = 57.0 .. 69.5 m along the route): the triangle (w_F 7.6 m) must squeeze laterally
  - box: {center: [28.822, 65.76], size: [12.5, 5.0], yaw_deg: 56.689}
  - box: {center: [38.349, 59.499], size: [12.5, 5.0], yaw_deg: 56.689}
  # passage 2 just after the corner (81,24), on leg (81,24)->(56,6): a 3.0 m canal, 8.5 m
  # long, starting 1 m after the corner (s = 177.0 .. 185.5 m): only a single file fits
  - box: {center: [78.492, 18.498], size: [8.5, 3.0], yaw_deg: -144.246}
  - box: {center: [74.987, 23.367], size: [8.5, 3.0], yaw_deg: -144.246}
  # open water elsewhere: islands well clear of the route (they never narrow it)
  - circle: {center: [60, 50], radius: 8}
  - polygon: {points: [[30, 18], [40, 14], [44, 26], [34, 30]]}
  - circle: {center: [10, 75], radius: 3}
