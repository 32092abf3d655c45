# The proposed law's gains of the paper's Table 2 (Case 1). w1 is not a gain: it comes from the task.
controller: ppc
description: Paper, Table 2 (Case 1, free-space sinusoids).
t_u: 0.1   # s; not given by the paper; chosen from `python -m ppc_gym.t_u_sweep` (docs/case1.md, "Start-up")
w2: [3.0, 3.5, 3.5, 3.5, 3.5, 3.5, 3.5]
a: [15, 15, 15, 10, 10, 15, 10]
c: [35, 35, 35, 30, 30, 30, 15]
