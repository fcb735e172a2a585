# The paper's multi-collision task (fig:collision_task_setup): move down to the
# table (contact 1, along z), slide along +y pressing 10 N down into a wall
# (contact 2, along y), slide along the wall in +x pressing the table and the
# wall (force control on z and y) into a block (contact 3, along x), hold, back off.
# The expected contacts are deliberately wrong (tab:contact_preds): 0.12 m off
# along z, 0.09 m along y, 0.1 m along x. Walls are 3 cm high so that only the
# tool can touch them (link 7, radius 7 cm, starts at the tool's top face, z 0.24).
name: multi_collision
seed: 0
time_step: 0.001
trials: 1
tool: {size: [0.08, 0.08, 0.04], mass: 0.4, friction: 0.6, hydroelastic_modulus: 1.0e5, relaxation_time: 0.0005}
table: {center: [0.6, 0.0, 0.1], size: [0.8, 1.2, 0.2], friction: 0.3}
obstacles:
  - {name: wall, center: [0.6, 0.22, 0.215], size: [0.4, 0.04, 0.03], friction: 0.3}    # face at y = 0.20
  - {name: block, center: [0.73, 0.14, 0.215], size: [0.06, 0.12, 0.03], friction: 0.3} # face at x = 0.70, against the wall
plan:
  start: [0.5, -0.2, 0.33]
  segments:
    - {to: [0.5, -0.2, 0.215], duration: 1.5}                       # 1: down to the table
    - {to: [0.5, 0.175, 0.215], duration: 2.5, force: [0, 0, -10]}  # 2: slide +y into the wall (face 0.20)
    - {to: [0.675, 0.175, 0.215], duration: 2.0, force: [0, 10, -10]}  # 3: along the wall into the block (face 0.70)
    - {to: [0.675, 0.175, 0.215], duration: 0.5, force: [0, 10, -10]}  # hold against all three
    - {to: [0.62, 0.12, 0.28], duration: 1.5}                       # back off and lift
expected_contacts:             # true: table z 0.22, wall y 0.16, block x 0.66
  - {name: table, kind: collision, position: [0.51, -0.21, 0.34], std: [0.3, 0.3, 0.3], segment: 0}
  - {name: wall, kind: collision, position: [0.51, 0.07, 0.23], std: [0.2, 0.2, 0.2], segment: 1}
  - {name: block, kind: collision, position: [0.76, 0.15, 0.23], std: [0.2, 0.2, 0.2], segment: 2}
controller:                    # the whole framework: AVIC, modes, contact handling
  kind: avic
  stiffness_free: [300, 300, 300, 30, 30, 30]
  stiffness_max: [2000, 2000, 2000, 150, 150, 150]
mode_detection: {enabled: true}
contact_handling: {enabled: true, desired_impact_force_N: 8.0, initial_approach_speed_m_s: 0.05}
