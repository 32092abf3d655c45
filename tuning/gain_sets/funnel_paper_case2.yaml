# Two-funnel PPC with the paper's Case 2 values for S0 and E0 (docs/method.md, "The baselines").
# The paper gives no values for the other joints: they take E0's (our choice, not the paper's). S1 with S0's
# K_q = 0.1 drifted 0.54 rad in Case 2 (measured), so it would have been the extrapolation, not the law, that failed.
# rho_q: "w1" makes the position funnel the task's safety bound (the paper's 0.033 / 0.024 are its w1).
controller: funnel
description: Paper's two-funnel PPC, Case 2 gains (S0, E0); other joints take E0's.
K_q: [0.1, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]
K_y: [0.1, 0.4, 0.4, 0.4, 0.4, 0.4, 0.4]
rho_q: w1
rho_y: [0.5, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3]
scaled: false
halt_limit: 0.9
