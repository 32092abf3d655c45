# Search space of the proposed law's gains for `ppc-gym tune` (log-uniform per joint).
# w1 is never searched: it is the safety bound from the geometry.
controller: ppc
base: ppc_paper_case1        # gain set whose values seed the first trial (the paper's)
t_u: 0.1
a: [2.0, 60.0]
c: [5.0, 400.0]              # hand tuning on the training payloads found S0/S1 best at c 250, w2 1.0:
w2: [0.5, 10.0]              # the space reaches past that (it stopped at c 150, w2 1 before)
payloads: [0.0, 1.8]         # each trial runs these, heaviest first, and is pruned once one already scores worse
                             # than the best completed trial; the score is the worst payload's
violation_penalty: 10.0      # added per unit of max |e|/w1 above 1 (a broken bound) and per halt; with
                             # --sampler cmaes also per unit of the fraction of steps outside the law's domain
                             # (TPE has no domain term here: it takes a broken bound and a left domain as constraints)
target_error_ratio: 1.0      # feasible (for TPE's constraint and the gains returned) only below this max |e|/w1
                             # after t_u: 1 is the bound itself, less keeps a margin for unseen payloads
objective: rmste             # the score: mean RMSTE/w1 ("rmste"), or that plus the worst max |e|/w1 ("margin")
saturation_weight: 0.1       # per unit of the largest fraction of steps a torque is saturated: without it the widened
                             # space let the search pick gains that chatter at the torque limits (8-10 s of 10)
