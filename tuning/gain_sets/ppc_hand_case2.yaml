# Shelf-task gains (Cases 2 and 3) found by hand, on the training payloads 0 and 1.8 kg only,
# looking at the ideal plant and the plant with the one-step command delay.
controller: ppc
description: Hand-tuned for the shelf task from the paper's Case 2 gains (training payloads 0 and 1.8 kg, ideal and delayed plant).
procedure: >-
  Start from the paper's Case 2 gains: every bound holds on the ideal plant (worst |e|/w1 0.163), but
  with the command delay S1 chatters at its torque limit 65 % of the time at 0 kg and 60 % at 1.8 kg
  (worst 0.51-0.52). Halving S1's c (15) stopped the chatter at 0 kg but not at 1.8 kg (66 %). Raising
  w2 to 3.5 on S0 and E0 and to 7 on S1 cut it to 11 % at 1.8 kg (worst 0.471, 0.163 at 0 kg; 0.361
  at 1.8 kg on the ideal plant). Combining both (c 15, w2 7) or going further (w2 10, a 25, c 20)
  chattered more again (17 %, 48 %). Kept: w2 3.5 / 7 / 3.5 on S0 / S1 / E0, a and c the paper's.
runs: 16            # simulations run by hand (4 tries x 2 payloads x 2 plants), 6.1 simulated s each
unsafe_runs: 9      # runs that broke a bound or left the law's domain for a while
bound_broken_runs: 0  # none broke a bound
t_u: 0.1
w2: [3.5, 7.0, 3.5, 3.5, 3.5, 3.5, 3.5]
a: [10, 15, 10, 10, 10, 15, 10]
c: [37, 35, 30, 30, 30, 30, 15]
