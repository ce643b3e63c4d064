# A map without via points: OMPL must find the way itself around staggered walls and islands.
# Used by bench/plan_bench.py (planner time and length vs the exact shortest route).
name: maze
bounds: [-4, 0, 104, 60]         # room behind the start and past the goal for wide formations
start: [6, 30]
goal: [94, 30]
obstacles:
  - box: {center: [24, 19], size: [4, 38]}          # wall from the south shore, gap y 38..60
  - box: {center: [50, 41], size: [4, 38]}          # wall from the north shore, gap y 0..22
  - box: {center: [76, 19], size: [4, 38]}          # wall from the south shore, gap y 38..60
  - circle: {center: [37, 44], radius: 4}           # island between walls 1 and 2
  - circle: {center: [63, 10], radius: 3.5}         # island in the southern gap
  - polygon: {points: [[12, 44], [17, 50], [11, 55], [6, 49]]}       # rock north-west
  - polygon: {points: [[86, 40], [92, 44], [90, 52], [84, 50]]}      # rock north-east
  - box: {center: [37, 10], size: [8, 6], yaw_deg: 30}               # shoal south of island 1
