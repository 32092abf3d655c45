# Case 2/3 gains: S0 and E0 from the paper's section 6, the other joints from Table 2 (Case 1).
controller: ppc
description: Paper, Case 2 (S0, E0 from section 6; others from Table 2).
t_u: 0.1   # s; not given by the paper; chosen from `python -m ppc_gym.t_u_sweep` (docs/case1.md, "Start-up")
w2: [2.5, 3.5, 2.5, 3.5, 3.5, 3.5, 3.5]
a: [10, 15, 10, 10, 10, 15, 10]
c: [37, 35, 30, 30, 30, 30, 15]
