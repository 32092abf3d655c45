"""Planning: references, collision world (FCL), planner (OMPL), Monte Carlo error bounds.

Submodules import their heavy dependencies (fcl, ompl, toppra) themselves, so that
`ppc_gym.planning.trajectory` stays usable without them.
"""
