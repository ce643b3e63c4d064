# Maritime Robotics Otter USV, 3-DOF manoeuvring model (surge, sway, yaw).
# Source: T. I. Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control, 2nd ed.
# (Wiley 2021), and the Otter parameters of Fossen's open Marine Systems Simulator /
# Python Vehicle Simulator; docs/design.md "The vessel model" gives each derivation.
name: otter
length_m: 2.0                 # L
beam_m: 1.08                  # B (the hull box's width)
mass_kg: 80.0                 # 55 kg hull + 25 kg payload
cg_x_m: 0.153                 # centre of gravity ahead of the body origin
inertia_z_kgm2: 16.01         # yaw inertia about the body origin
added_mass:                   # -X_udot, -Y_vdot, -N_rdot (positive)
  surge_kg: 5.5               # 0.1 x hull mass
  sway_kg: 82.5               # 1.5 x hull mass
  yaw_kgm2: 27.2              # 1.7 x yaw inertia
linear_damping:               # -X_u, -Y_v, -N_r (positive)
  surge_ns_per_m: 77.55       # 2 x 119.7 N of thrust at the 3.086 m/s top speed
  sway_ns_per_m: 1160.0       # balances the Munk moment: docs/design.md "The vessel model"
  yaw_nms: 43.2               # (I_z + added yaw mass) / T_yaw, T_yaw = 1 s
quadratic_yaw_damping_nms2: 432.0   # 10 x the linear yaw damping
crossflow:
  draft_m: 0.195              # of one pontoon
  drag_coefficient: 1.0       # Hoerner's 2-D curve at B/2T = 0.64 (pontoon beam 0.25 m)
  strips: 20
water_density_kgm3: 1026.0
propellers:
  y_m: [0.395, -0.395]        # port (left), starboard; both on the body's x = 0 axis
  k_forward: 0.01108          # thrust = k n|n| [N per (rad/s)^2]
  k_reverse: 0.006445
  n_max_rad_s: 103.93         # 119.7 N forward each
  n_min_rad_s: -101.7         # 66.7 N reverse each
  time_constant_s: 1.0        # first-order lag of the propeller speed
