# Cases 2 and 3 of the paper: the hand moves from the middle layer of a bookshelf to the lower
# one, folding upper and lower arm back out of the shelf and in again (docs/method.md, "The paper's cases").
# Case 3 is this task with a 1.8 kg payload (ppc_gym.tasks.CASES).
# start / goal: joint configurations found once by inverse kinematics (hand 0.74 m out from the
# S0 axis at z = 0.47 m, and 0.66 m out at z = 0.12 m, hand horizontal, clearance 44 / 72 mm).
id: BaxterShelfPPC-v0
case: case2
description: Baxter's right arm moves its hand between two layers of a bookshelf (planned, Monte Carlo bounds).
model: shelf.xml
scene: shelf.xml
joints: [right_s0, right_s1, right_e0, right_e1, right_w0, right_w1, right_w2]
labels: [S0, S1, E0, E1, W0, W1, W2]
speed_limit: [3.5, 3.5, 3.5, 3.5, 4.0, 4.0, 4.0]   # rad/s, the paper's Table 1
duration_s: auto   # the planned trajectory's duration
start: [0.0, -1.278, 0.0, 2.016, 0.0, -0.737, 0.0]
goal: [-0.934, 0.19, 0.979, 1.898, -0.627, -1.175, 0.0]
planner:
  # RRT (the paper's, and the library default) needed 25 s with range 1.0 / goal bias 0.2 and failed
  # in 40 s with OMPL's default range on this scene; RRTConnect solves it in a few seconds.
  algorithm: rrtconnect
  max_checks: 200000   # states the search may check: it stops on this count, never on the clock
  time_limit_s: 600.0  # a safety net only: a plan past it is an error, never a different path
  margin: 0.02
  simplify_steps: 100
  seed: 0
trajectory:
  accel_limit: 2.0
  speed_scale: 1.0
  hold_s: 1.0
bounds:
  d_min: 0.0
  samples: 3000
  configurations: 3
  certify_points: 60
  certify_samples: 40
  certify_shrink: true
  seed: 0
reference:
  kind: planned
w1: search
payload_kg: 0.0
max_payload_kg: 2.2   # Baxter's rated payload
gains:
  ppc: ppc_paper_case2
  pid: pid_paper
  funnel: funnel_paper_case2
gains_case3:
  funnel: funnel_paper_case3
