# The paper map (maps/paper.yaml) with every coordinate and size doubled, for vessels whose
# hulls and zones do not fit the original (the Otter USV: 2.0 m x 1.08 m, danger radius
# 1.6 m). Passages: 12.8 m between the walls of passage 1, a 6.0 m canal at passage 2.
name: paper_x2
bounds: [0, 0, 180, 180]
start: [12, 12]
via: [[44, 90], [90, 160], [162, 160], [162, 48]]
goal: [112, 12]
obstacles:
  # passage 1 on leg (44,90)->(90,160): 12.8 m gap between two walls, 25 m long
  - box: {center: [57.644, 131.52], size: [25.0, 10.0], yaw_deg: 56.689}
  - box: {center: [76.698, 118.998], size: [25.0, 10.0], yaw_deg: 56.689}
  # passage 2 just after the corner (162,48), on leg (162,48)->(112,12): a 6.0 m canal,
  # 17 m long, starting 2 m after the corner
  - box: {center: [156.984, 36.996], size: [17.0, 6.0], yaw_deg: -144.246}
  - box: {center: [149.974, 46.734], size: [17.0, 6.0], yaw_deg: -144.246}
  # open water elsewhere
  - circle: {center: [120, 100], radius: 16}
  - polygon: {points: [[60, 36], [80, 28], [88, 52], [68, 60]]}
  - circle: {center: [20, 150], radius: 6}
