# Case 1 of the paper: free space, sinusoids on all seven joints, 10 s (docs/method.md, "The paper's cases").
id: BaxterFreeSinePPC-v0
case: case1
description: Baxter's right arm tracks sinusoids on all seven joints in free space.
model: free_space.xml
joints: [right_s0, right_s1, right_e0, right_e1, right_w0, right_w1, right_w2]
labels: [S0, S1, E0, E1, W0, W1, W2]
speed_limit: [3.5, 3.5, 3.5, 3.5, 4.0, 4.0, 4.0]   # rad/s, the paper's Table 1
duration_s: 10.0
reference:
  kind: sinusoid
  amplitude: [1.0, 1.5, 1.5, 0.3, 1.5, 1.4, 1.7]
  period_s: [10.0, 20.0, 10.0, 10.0, 10.0, 10.0, 10.0]
  offset: [-0.27, -1.05, -0.001, 0.49, -0.08, -0.06, 0.03]
w1: [0.05, 0.05, 0.05, 0.05, 0.075, 0.05, 0.075]
payload_kg: 0.0
max_payload_kg: 2.2   # Baxter's rated payload
gains:
  ppc: ppc_paper_case1
  pid: pid_paper
  funnel: funnel_paper_case2
