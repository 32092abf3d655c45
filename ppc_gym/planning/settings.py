"""A planned task's settings (its `planner:`, `bounds:` and `trajectory:` blocks), as models of the
one settings layer: no OMPL, FCL or toppra needed to read and check them."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from ppc_gym.settings import Count, Fraction, NonNegative, NonNegativeInt, Positive, Settings

ALGORITHMS = ("rrt", "rrtconnect", "rrtstar")  # OMPL's RRT, RRTConnect, RRTstar


class PlannerSettings(Settings):
    """The planner stops on counts, never on the clock, so that its path is a function of its inputs
    and seed alone (the same idle or loaded): `max_checks` states checked for the search, then
    `simplify_steps` shortcut attempts. `time_limit_s` is only a safety net: a plan that runs past
    it is refused with an error, never returned cut short."""

    algorithm: str = "rrt"  # one of ALGORITHMS, any case
    max_checks: Count = 200_000  # states the search may check before it gives up (no path: an error)
    time_limit_s: Positive = 600.0  # wall-clock safety net of the whole plan; past it: an error
    margin: NonNegative = 0.02  # m: clearance every planned state must keep
    resolution: Positive = 0.005  # fraction of the space's extent between motion checks (OMPL's unit)
    range: NonNegative = 0.0  # RRT step length, rad; 0 lets OMPL choose
    goal_bias: Annotated[float, Field(ge=0, le=1)] = 0.05
    simplify_steps: NonNegativeInt = 100  # shortcut attempts per simplification pass; 0 skips it
    seed: NonNegativeInt = 0
    # the collision world of planning, bounds and certificate: "fcl" (the exact reference, the
    # shipped tasks' choice) or "mujoco" (mj_geomDistance, ~20x faster; boxes agree to ~3e-6 rad)
    collision: Literal["fcl", "mujoco"] = "fcl"

    @model_validator(mode="before")
    @classmethod
    def _no_simplify_s(cls, raw):
        if isinstance(raw, dict) and "simplify_s" in raw:
            raise ValueError(
                "simplify_s is no longer a setting: simplification is a fixed number of steps "
                "(simplify_steps; 0 skips it), so that the path does not depend on the machine's speed"
            )
        return raw

    @field_validator("algorithm")
    @classmethod
    def _known_algorithm(cls, name: str) -> str:
        if name.lower() not in ALGORITHMS:
            raise ValueError(f"one of {list(ALGORITHMS)}")
        return name


class BoundsSettings(Settings):
    """The Monte Carlo bound search and its tube certificate (ppc_gym.planning.bounds)."""

    d_min: NonNegative = 0.0  # m: clearance the whole box must keep
    samples: NonNegativeInt | None = 2000  # Monte Carlo budget per configuration (reproducible); None: use time
    time_s: Positive = 5.0  # wall-time budget per configuration when samples is None (the paper's)
    configurations: Count = 3  # q_c and its nearest low-clearance neighbours on the path
    neighbour_spacing: NonNegative = 0.05  # rad: the extra configurations are at least this far apart
    w_max: Positive = 0.5  # rad: cap of a per-joint bound where nothing is hit within the limits
    min_step: Positive = 1e-3  # rad: smallest ray step of the per-joint search
    tol: Positive = 1e-4  # rad: bisection tolerance
    certify_points: Count = 50  # trajectory points at which the tube is sampled
    certify_samples: Count = 40  # samples per point
    certify_shrink: bool = True  # shrink the box until a certification round is collision-free
    certify_rounds: Count = 10
    seed: NonNegativeInt = 0


class TrajectorySettings(Settings):
    """The time parameterisation of the planned path (ppc_gym.planning.pipeline)."""

    accel_limit: Positive = 2.0  # rad/s^2, every joint (the paper gives none)
    speed_scale: Fraction = 1.0  # fraction of the task's speed_limit the trajectory may use
    hold_s: NonNegative = 1.0  # rest at the goal after the motion
    check_margin: NonNegative | None = None  # m: q_d must keep this clearance (default: planner margin / 2)
    max_refinements: NonNegativeInt = 6
