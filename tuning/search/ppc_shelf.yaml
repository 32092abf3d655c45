# Search space of the proposed law's gains on the shelf task for `ppc-gym tune case2 --space ppc_shelf`.
# w1 is never searched: it is the safety bound from the geometry.
controller: ppc
base: ppc_paper_case2        # the paper's Case 2 gains seed the first trial
t_u: 0.1
a: [2.0, 60.0]
c: [5.0, 150.0]
w2: [1.0, 10.0]
payloads: [0.0, 1.8, 2.2]    # each trial runs every payload; the score is the worst one
violation_penalty: 10.0      # added per unit of max |e|/w1 above 1 (a broken bound)
