# PID in torque (docs/method.md, "The baselines"). S0 and E0: the paper's gains; the other joints: Baxter's
# Gazebo simulator (baxter_simulator, baxter_sim_controllers.yaml, right-arm position gains), which S0 and E0 match.
controller: pid
description: Paper's PID (S0, E0) with baxter_simulator gains for the other joints.
P: [700, 10000, 4500, 5500, 1000, 900, 1000]
I: [0.01, 100, 35, 60, 30, 0.1, 0.1]
D: [0.01, 100, 1, 2, 0.01, 0.01, 0.01]
anti_windup: false
