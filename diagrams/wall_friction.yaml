# The paper's H3 task (fig:pb-shahbaz-task, sec:exp-hyb-sys): down to the table,
# slide along +x into a wall, then slide along the wall in +y pressing the table
# (10 N) and the wall (30 N). The wall's friction (obstacles[0].friction) is the
# parameter H3 varies: training on 0.1-0.7, testing on 0.9. The wall is 3 cm high
# so that only the tool can touch it (link 7 starts at the tool's top face, z 0.24).
name: wall_friction
seed: 0
time_step: 0.001
trials: 1
tool: {size: [0.08, 0.08, 0.04], mass: 0.4, friction: 1.0, hydroelastic_modulus: 1.0e5, relaxation_time: 0.0005}
table: {center: [0.6, 0.0, 0.1], size: [0.8, 1.2, 0.2], friction: 0.2}
obstacles:
  - {name: wall, center: [0.66, 0.02, 0.215], size: [0.04, 0.5, 0.03], friction: 0.6}   # face at x = 0.64
plan:
  start: [0.46, -0.12, 0.245]
  segments:
    - {to: [0.46, -0.12, 0.215], duration: 1.2}                        # 1: down to the table
    - {to: [0.61, -0.12, 0.215], duration: 1.0, force: [0, 0, -10]}    # 2: slide +x into the wall (contact at x 0.60)
    - {to: [0.61, 0.16, 0.215], duration: 2.0, force: [30, 0, -10]}    # 3: along the wall, pressing it
    - {to: [0.61, 0.16, 0.215], duration: 0.5, force: [30, 0, -10]}    # hold
expected_contacts:
  - {name: table, kind: collision, position: [0.46, -0.12, 0.22], std: [0.05, 0.05, 0.05]}
  - {name: wall, kind: collision, position: [0.60, -0.12, 0.215], std: [0.05, 0.05, 0.05]}
controller:
  kind: impedance
  impedance_gains: max
  stiffness_free: [300, 300, 300, 30, 30, 30]
  stiffness_max: [2000, 2000, 2000, 150, 150, 150]
