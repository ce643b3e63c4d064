# Open water, a straight 160 m route along +x, no obstacles (Fig. 6 and 20-vehicle scenarios):
# every UO meets the formation while it cruises, and the formation has settled before it
# stops at the goal (arrival at t = 78 s at 2.058 m/s).
name: open_long
bounds: [-30, -50, 200, 50]
start: [0, 0]
goal: [160, 0]
obstacles: []
