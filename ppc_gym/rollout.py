"""The closed loop: a controller tracks a reference on a plant, one physics step at a time."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ppc_gym.control import Controller
from ppc_gym.plant import Plant
from ppc_gym.planning.trajectory import Reference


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


def rollout(plant: Plant, controller: Controller, reference: Reference, q0=None, payload_kg: float = 0.0,
            seed: int | None = None, progress: bool = False) -> Trace:
    """Run the reference to its end (or to a safety halt) from rest at q0 (default q_d(0))."""
    if abs(reference.dt - plant.dt) > 1e-12:
        raise ValueError(f"reference step {reference.dt} s differs from the plant's {plant.dt} s")
    if reference.q.shape[1] != plant.n:
        raise ValueError(f"reference has {reference.q.shape[1]} joints, plant controls {plant.n}")
    plant.reset(reference.q[0] if q0 is None else q0, payload_kg=payload_kg, seed=seed)
    controller.reset()
    N, n = reference.q.shape
    rec = {k: np.zeros((N, n)) for k in ("q", "dq", "tau", "tau_cmd")}
    saturated = np.zeros((N, n), dtype=bool)
    violation = np.zeros((N, n), dtype=bool)
    contact = np.zeros(N, dtype=bool)
    has_lambda = hasattr(controller, "lambda2")
    lam1 = np.zeros((N, n)) if has_lambda else None
    lam2 = np.zeros((N, n)) if has_lambda else None
    steps = range(N)
    if progress:
        from tqdm import tqdm
        steps = tqdm(steps, desc=f"{controller.name}", unit="step", unit_scale=True, leave=False)
    end = N
    for k in steps:
        q, dq = plant.measure()
        tau_cmd = controller(reference.t[k], q, dq, reference.q[k], reference.dq[k])
        rec["q"][k], rec["dq"][k], rec["tau_cmd"][k] = q, dq, tau_cmd
        violation[k] = controller.domain_violation
        if has_lambda:
            lam1[k], lam2[k] = controller.lambda1, controller.lambda2
        if controller.halted:
            end = k + 1
            break
        rec["tau"][k] = plant.step(tau_cmd)
        saturated[k] = plant.saturated
        contact[k] = plant.contact
    cut = slice(0, end)
    return Trace(t=reference.t[cut], qd=reference.q[cut], dqd=reference.dq[cut],
                 **{k: v[cut] for k, v in rec.items()}, saturated=saturated[cut], domain_violation=violation[cut],
                 contact=contact[cut], lambda1=None if lam1 is None else lam1[cut],
                 lambda2=None if lam2 is None else lam2[cut], halted=controller.halted)
