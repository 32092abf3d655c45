"""Pick and place: a payload that the hand grasps at one moment of the motion and releases at another.

A pick task's reference is a round trip: the planned path out (start -> goal, with its rest at the goal)
and the same path back (goal -> start, the outbound rows reversed in time, with a rest at the start).
The hand grasps the payload at a moment of the outbound motion and releases it at a moment of the
return: out loaded, back empty. Both moments lie in windows of the task file (`pick:`), as fractions of
the motion's duration (0: the moment the arm leaves the start, or the goal; 1: the moment it arrives).

Every configuration of the return is a configuration of the outbound path (the same rows, reversed), so
the bounds w1 certified along the planned path (ppc_gym.planning.bounds.certify_tube) hold for the whole
round trip: the tube around the return is the tube around the path out.

Within a run, the payload's mass is a schedule of (control step, mass) changes that the closed loop
applies before the step is measured (ppc_gym.rollout). The moments of a mass follow from the mass by a
fixed rule (`moments`), so that every run at a mass is the same run, and a comparison's held-out masses
come with held-out moments: the grasp fraction within its window is the fractional part of
(mass in grams) x (golden ratio - 1), the release fraction that of (mass in grams) x (sqrt 2 - 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from pydantic import Field, model_validator

from ppc_gym.planning.trajectory import Reference
from ppc_gym.settings import Settings

Share = Annotated[float, Field(ge=0, le=1)]
GRASP_STRIDE = (math.sqrt(5.0) - 1.0) / 2.0  # golden ratio - 1: grams spread evenly over the grasp window
RELEASE_STRIDE = math.sqrt(2.0) - 1.0  # another irrational stride: the release is not tied to the grasp


class PickSettings(Settings):
    """A task file's `pick:` block: where in the motion the grasp and the release may happen."""

    grasp_window: Annotated[list[Share], Field(min_length=2, max_length=2)] = [0.1, 0.5]  # of the motion out
    release_window: Annotated[list[Share], Field(min_length=2, max_length=2)] = [0.0, 0.4]  # of the motion back
    hold_s: Annotated[float, Field(ge=0)] = 1.0  # s: rest at the start after the return

    @model_validator(mode="after")
    def _ordered(self):
        for name in ("grasp_window", "release_window"):
            low, high = getattr(self, name)
            if low > high:
                raise ValueError(f"{name} must be [low, high] with low <= high, got {[low, high]}")
        return self


@dataclass(frozen=True)
class Pick:
    """One run's pick: the mass and the moments (s from the start of the run) of grasp and release."""

    mass_kg: float
    grasp_s: float
    release_s: float

    def payload_steps(self, dt: float) -> tuple[tuple[int, float], ...]:
        """The run's payload schedule: (control step, mass from that step on), grasp then release."""
        return ((round(self.grasp_s / dt), self.mass_kg), (round(self.release_s / dt), 0.0))

    def summary(self) -> dict:
        return {"mass_kg": self.mass_kg, "grasp_s": self.grasp_s, "release_s": self.release_s}


@dataclass(frozen=True)
class RoundTrip:
    """A round trip's reference and the times its motions begin and end (s)."""

    reference: Reference
    out: tuple[float, float]  # the outbound motion: leaves the start, reaches the goal
    back: tuple[float, float]  # the return: leaves the goal, reaches the start


def motion_end(reference: Reference) -> int:
    """The last step of a planned reference's motion (the rest at its goal follows)."""
    moving = np.flatnonzero(np.abs(reference.dq).max(axis=1) > 0.0)
    if moving.size == 0:
        raise ValueError("the reference never moves: a pick needs a motion")
    return int(moving[-1]) + 1


def round_trip(outbound: Reference, hold_s: float) -> RoundTrip:
    """The outbound reference (motion, then its rest at the goal), then its motion reversed in time, then
    a rest of `hold_s` at the start. The return's rows are the outbound motion's rows in reverse order
    (velocities negated): no configuration is added."""
    end = motion_end(outbound)
    back_q = outbound.q[end::-1][1:]  # goal ... start, the goal itself already held
    back_dq = -outbound.dq[end::-1][1:]
    rest = int(round(hold_s / outbound.dt))
    q = np.vstack([outbound.q, back_q, np.repeat(outbound.q[:1], rest, axis=0)])
    dq = np.vstack([outbound.dq, back_dq, np.zeros((rest, outbound.q.shape[1]))])
    t = np.arange(q.shape[0]) * outbound.dt
    leave_goal = outbound.steps - 1
    return RoundTrip(
        Reference(t=t, q=q, dq=dq),
        out=(0.0, end * outbound.dt),
        back=(leave_goal * outbound.dt, (leave_goal + end) * outbound.dt),
    )


def _fraction(mass_kg: float, stride: float) -> float:
    grams = round(float(mass_kg) * 1000.0)
    return (grams * stride) % 1.0


def moments(settings: PickSettings, trip: RoundTrip, mass_kg: float) -> Pick:
    """The pick of a mass: its grasp and release moments by the module's rule (fractions of their
    windows from the mass in grams; see the module's docstring)."""
    mass_kg = float(mass_kg)
    grasp = _within(settings.grasp_window, _fraction(mass_kg, GRASP_STRIDE), trip.out)
    release = _within(settings.release_window, _fraction(mass_kg, RELEASE_STRIDE), trip.back)
    return Pick(mass_kg, grasp, release)


def _within(window, share: float, span: tuple[float, float]) -> float:
    low, high = window
    start, end = span
    return start + (low + share * (high - low)) * (end - start)
