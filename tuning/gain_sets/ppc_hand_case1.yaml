# Case 1 gains found by hand, on the training payloads 0 and 1.8 kg of the ideal plant only
# (`python -m ppc_gym.labs` has the sliders; each try below is two runs, 0 and 1.8 kg).
controller: ppc
description: Hand-tuned for Case 1 from the paper's gains (training payloads 0 and 1.8 kg, ideal plant).
procedure: >-
  Start from the paper's Table 2 gains (worst |e|/w1 0.668 at 0 kg, 1.292 at 1.8 kg; S0 and S1 break
  their bounds in the start-up while they saturate). Change one thing at a time on S0 and S1 and keep
  what lowers the worst ratio at 1.8 kg: doubling c (70) helped (1.204); doubling w2 (6) hurt (1.596);
  lowering a (8) hurt (1.420); so raise a (30) with c 70 (1.121), or lower w2 (2) with c 70 (1.045);
  w2 2 with c 140 and W1's c doubled to 60 reached 0.927, then w2 1.5 / c 140 0.927, w2 1.0 / c 250
  0.810 (0.294 at 0 kg). Raising E0-W1 too (c 60, w2 2) gave 0.833: no better, so kept at the paper's.
  One step further (w2 0.7, c 400) reached 0.729 but S1 chattered at its torque limit 29 % of the time
  at 0 kg: rejected. Kept: w2 1.0 and c 250 on S0 and S1, W1's c 60, the rest the paper's.
runs: 24            # simulations run by hand (12 tries x 2 payloads), 10 simulated s each
unsafe_runs: 24     # of those, runs that broke a bound or left the law's domain (all 24 left it in the start-up)
bound_broken_runs: 8  # runs that broke a bound after t_u
t_u: 0.1
w2: [1.0, 1.0, 3.5, 3.5, 3.5, 3.5, 3.5]
a: [15, 15, 15, 10, 10, 15, 10]
c: [250, 250, 35, 30, 30, 60, 15]
