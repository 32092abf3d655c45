# Pick and place in the bookshelf (docs/pick.md): the shelf task's planned path out (middle layer to
# lower layer) and back again in one episode. The hand grasps the payload (payload_kg, or the mass the
# env draws) at a moment of the motion out and releases it at a moment of the return: out loaded, back
# empty. The moments follow from the mass (ppc_gym.planning.pick.moments) within the windows below.
# The bounds w1 are the shelf path's certified ones: the return runs through the same configurations.
id: BaxterShelfPickPPC-v0
case: pick
description: Pick and place in the shelf, out loaded and back empty (planned round trip, Monte Carlo bounds, a payload grasped and released mid-motion).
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
payload_kg: 1.8   # kg grasped (the paper's Case 3 mass); the env may draw it per episode
max_payload_kg: 2.2   # Baxter's rated payload
gains:
  ppc: ppc_paper_case2
  pid: pid_paper
  funnel: funnel_paper_case2
pick:
  grasp_window: [0.1, 0.5]    # fraction of the motion out at which the hand grasps (0: leaves the start)
  release_window: [0.0, 0.4]  # fraction of the return at which it releases (0: leaves the goal)
  hold_s: 1.0                 # s at rest at the start after the return
