# Two-funnel PPC retuned by the paper for Case 3 (1.8 kg payload): S0 K_q=0.3, K_y=0.5, rho_y=0.7;
# E0 K_q=0.7, K_y=0.7, rho_y=0.7. The other joints take E0's values, as in funnel_paper_case2.
controller: funnel
description: Paper's two-funnel PPC, Case 3 retuned gains (S0, E0); other joints take E0's.
K_q: [0.3, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7]
K_y: [0.5, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7]
rho_q: w1
rho_y: [0.7, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7]
scaled: false
halt_limit: 0.9
