# Open water for the Level 2 scenarios: a straight 100 m route along +x, no obstacles.
name: open
bounds: [-20, -45, 180, 45]
start: [0, 0]
goal: [100, 0]        # the Level 2 tests cruise on past it (x up to 170 m)
obstacles: []
