# The generic env: any MJCF arm with hinge joints driven by torque (motor) actuators.
# Not a task: it has no model of its own. gym.make("PPCTracking-v0", model_xml=PATH,
# reference={"t": [...], "q_d": [[...], ...]}, w1=[...]) or reference={"start": [...], "goal": [...]}
# (planned; w1 searched from the scene). The keys under `kwargs` are defaults that gym.make overrides.
id: PPCTracking-v0
generic: true
description: Safe tracking with the proposed PPC law as inner loop, for any torque-driven hinge arm.
kwargs:
  gravity_compensation: true
  decision_interval: 50
  decision: step
