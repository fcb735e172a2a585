# The paper's impact-less transition task (fig:exp-impactless_task): touch down
# on surface A (1), slide +y pressing 10 N; midway the surface changes to B
# with higher friction (2), into wall_1; slide along wall_1 in +x pressing the
# table and the wall (3); slide -y to the parallel wall_2, crossing B -> A (4);
# lift off. Combined with the tool's 0.6 (2ab/(a+b)): A 0.3, B 0.6, bare table 0.4.
# The A/B boundary is at y = 0 (the tool's 8 cm footprint straddles it for
# |y| < 0.04). Only the collisions are expected; the A->B and B->A transitions
# are left to be discovered. Walls are 3 cm high so that only the tool can
# touch them (link 7, radius 7 cm, starts at the tool's top face, z 0.24).
name: impactless
seed: 0
time_step: 0.001
trials: 1
tool: {size: [0.08, 0.08, 0.04], mass: 0.4, friction: 0.6, hydroelastic_modulus: 1.0e5, relaxation_time: 0.0005}
table: {center: [0.6, 0.0, 0.1], size: [0.8, 1.2, 0.2], friction: 0.3}
surfaces:
  - {name: A, center: [0.575, -0.15], size: [0.35, 0.30], friction: 0.2}  # y in [-0.30, 0]
  - {name: B, center: [0.575, 0.10], size: [0.35, 0.20], friction: 0.6}   # y in [0, 0.20]
obstacles:
  - {name: wall_1, center: [0.6, 0.22, 0.215], size: [0.4, 0.04, 0.03], friction: 0.3}   # face at y = 0.20
  - {name: wall_2, center: [0.6, -0.32, 0.215], size: [0.4, 0.04, 0.03], friction: 0.3}  # face at y = -0.30
plan:
  start: [0.5, -0.2, 0.33]
  segments:
    - {to: [0.5, -0.2, 0.215], duration: 2.5}                           # 1: down onto A
    - {to: [0.5, 0.175, 0.215], duration: 3.5, force: [0, 0, -10]}      # 2: A -> B, into wall_1
    - {to: [0.65, 0.175, 0.215], duration: 2.5, force: [0, 10, -10]}    # 3: along wall_1, on B
    - {to: [0.65, -0.275, 0.215], duration: 4.0, force: [0, 0, -10]}    # 4: B -> A, into wall_2
    - {to: [0.62, -0.2, 0.28], duration: 1.5}                           # lift off
# The collision guesses are a few cm off with 4-5 cm standard deviations, so that in trial 1
# the tool crosses A/B at the plan's speed on the base controller (a region of 0.2 m std
# would slow it over the whole slide and hide the surface change).
expected_contacts:             # true: table z 0.22, wall_1 y 0.16, wall_2 y -0.26
  - {name: table, kind: collision, position: [0.5, -0.2, 0.25], std: [0.05, 0.05, 0.05], segment: 0}
  - {name: wall_1, kind: collision, position: [0.5, 0.13, 0.22], std: [0.04, 0.04, 0.04], segment: 1}
  - {name: wall_2, kind: collision, position: [0.65, -0.23, 0.22], std: [0.04, 0.04, 0.04], segment: 3}
controller:                    # the whole framework: AVIC, modes, contact handling
  kind: avic
  stiffness_free: [300, 300, 300, 30, 30, 30]
  stiffness_max: [2000, 2000, 2000, 150, 150, 150]
mode_detection: {enabled: true}
contact_handling: {enabled: true, desired_impact_force_N: 8.0, initial_approach_speed_m_s: 0.05}
