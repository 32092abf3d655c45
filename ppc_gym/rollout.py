"""The closed loop: a controller tracks a reference on a plant, one physics step at a time."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ppc_gym.control import Controller
from ppc_gym.planning.trajectory import Reference
from ppc_gym.plant import Plant


@dataclass
class Trace:
    """Everything a run produced, one row per physics step (arrays of shape (N, n) or (N,))."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    dq: np.ndarray
    dqd: np.ndarray
    tau: np.ndarray  # torque applied (after saturation)
    tau_cmd: np.ndarray  # torque the controller asked for
    saturated: np.ndarray  # bool per joint
    domain_violation: np.ndarray  # bool per joint: the law left its domain
    contact: np.ndarray  # bool: arm touching the scene
    lambda1: np.ndarray | None = None
    lambda2: np.ndarray | None = None
    clearance: np.ndarray | None = None  # m, arm-obstacle distance (NaN where not computed)
    halted: bool = False
    extra: dict = field(default_factory=dict)

    @property
    def e(self) -> np.ndarray:
        return self.q - self.qd

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: getattr(self, k) for k in ("t", "q", "qd", "dq", "dqd", "tau", "tau_cmd", "saturated",
                                              "domain_violation", "contact")}
        out["e"] = self.e
        for k in ("lambda1", "lambda2", "clearance"):
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
        return out


class ClosedLoop:
    """The closed loop one physics step at a time: measure, control, actuate, record.

    `rollout()` runs it to the end; the Gymnasium env runs it a decision interval at a time and
    changes the gains in between. Every step is recorded (appending the step's fresh arrays to
    lists is far cheaper than writing rows of preallocated arrays); `arrays()` stacks them.
    """

    KEYS = ("q", "dq", "tau", "tau_cmd", "saturated", "domain_violation", "contact", "lambda1", "lambda2")

    def __init__(self, plant: Plant, controller: Controller, reference: Reference, record_lambda: bool = True):
        if abs(reference.dt - plant.dt) > 1e-12:
            raise ValueError(f"reference step {reference.dt} s differs from the plant's {plant.dt} s")
        if reference.q.shape[1] != plant.n:
            raise ValueError(f"reference has {reference.q.shape[1]} joints, plant controls {plant.n}")
        self.plant, self.controller, self.reference = plant, controller, reference
        self.has_lambda = record_lambda and hasattr(controller, "lambda2")
        self.k = 0

    @property
    def steps(self) -> int:
        return self.reference.steps

    @property
    def done(self) -> bool:
        """The reference has been run to its end, or the controller halted the robot."""
        return self.k >= self.steps or self.controller.halted

    def reset(self, q0=None, payload_kg: float = 0.0, seed: int | None = None) -> None:
        """Arm at rest at q0 (default q_d(0)), controller reset, records emptied."""
        self.plant.reset(self.reference.q[0] if q0 is None else q0, payload_kg=payload_kg, seed=seed)
        self.controller.reset()
        self.k = 0
        self._rec = {key: [] for key in self.KEYS}
        self._qd, self._dqd, self._t = self.reference.q, self.reference.dq, self.reference.t.tolist()

    def step(self) -> None:
        """One physics step at index k; on a safety halt the command is recorded but not applied."""
        k, plant, ctrl, rec = self.k, self.plant, self.controller, self._rec
        q, dq = plant.measure()
        tau_cmd = ctrl(self._t[k], q, dq, self._qd[k], self._dqd[k])
        rec["q"].append(q)
        rec["dq"].append(dq)
        rec["tau_cmd"].append(tau_cmd)
        rec["domain_violation"].append(np.array(ctrl.domain_violation))  # a copy: some laws reuse theirs
        if self.has_lambda:
            rec["lambda1"].append(ctrl.lambda1)
            rec["lambda2"].append(ctrl.lambda2)
        self.k = k + 1
        if ctrl.halted:  # the robot stops: nothing is applied at this step
            rec["tau"].append(np.zeros(plant.n))
            rec["saturated"].append(np.zeros(plant.n, dtype=bool))
            rec["contact"].append(False)
            return
        rec["tau"].append(plant.step(tau_cmd))
        rec["saturated"].append(plant.saturated.copy())
        rec["contact"].append(plant.contact)

    def run(self, steps: int | None = None) -> None:
        """Up to `steps` physics steps (default: to the end), stopping early when done."""
        stop = self.steps if steps is None else min(self.steps, self.k + steps)
        while self.k < stop and not self.controller.halted:
            self.step()

    def last(self, key: str):
        """The record of the last step for key (one of KEYS)."""
        return self._rec[key][-1]

    def arrays(self, start: int = 0, stop: int | None = None, keys=KEYS) -> dict[str, np.ndarray]:
        """Records of steps start..stop-1 as arrays (N, n), or (N,) for contact."""
        stop = self.k if stop is None else stop
        out = {}
        for key in keys:
            if key in ("lambda1", "lambda2") and not self.has_lambda:
                continue
            rows = self._rec[key][start:stop]
            dtype = bool if key in ("saturated", "domain_violation", "contact") else float
            out[key] = np.array(rows, dtype=dtype) if rows else np.zeros((0,) if key == "contact" else
                                                                          (0, self.plant.n), dtype=dtype)
        return out

    def trace(self) -> Trace:
        """Everything recorded so far as a Trace."""
        cut = slice(0, self.k)
        rec = self.arrays()
        ref = self.reference
        return Trace(t=ref.t[cut], qd=ref.q[cut], dqd=ref.dq[cut], q=rec["q"], dq=rec["dq"], tau=rec["tau"],
                     tau_cmd=rec["tau_cmd"], saturated=rec["saturated"], domain_violation=rec["domain_violation"],
                     contact=rec["contact"], lambda1=rec.get("lambda1"), lambda2=rec.get("lambda2"),
                     halted=self.controller.halted)


def rollout(plant: Plant, controller: Controller, reference: Reference, q0=None, payload_kg: float = 0.0,
            seed: int | None = None, progress: bool = False) -> Trace:
    """Run the reference to its end (or to a safety halt) from rest at q0 (default q_d(0))."""
    loop = ClosedLoop(plant, controller, reference)
    loop.reset(q0, payload_kg=payload_kg, seed=seed)
    if not progress:
        loop.run()
        return loop.trace()
    from tqdm import tqdm

    with tqdm(total=loop.steps, desc=f"{controller.name}", unit="step", unit_scale=True, leave=False) as bar:
        while not loop.done:
            loop.run(1000)
            bar.update(loop.k - bar.n)
    return loop.trace()
