# A canal only a single file fits: 3.0 m between its banks, 16 m long, the only way through a
# breakwater that spans the whole map. The paper triangle (w_F 7.6 m) cannot squeeze enough
# laterally (lateral-2.0 has w_F 5.6 m), nor can two lanes: the fleet passes in single file.
name: canal
bounds: [0, 0, 80, 40]
start: [6, 20]
goal: [74, 20]
obstacles:
  - box: {center: [40, 9.25], size: [16, 18.5]}     # south bank: y 0 .. 18.5
  - box: {center: [40, 30.75], size: [16, 18.5]}    # north bank: y 21.5 .. 40
  - circle: {center: [16, 6], radius: 3}            # buoys in the approaches
  - circle: {center: [64, 33], radius: 3}
