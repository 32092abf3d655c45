"""A torque-controlled arm as the real robot behaves: 1 kHz, own-link gravity compensation,
saturation at the effort limits, encoder measurements (optional noise and one-step delay)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ppc_gym.plant.model import PAYLOAD_BODY, load_model, robot_bodies, set_payload

# np.clip's Python wrapper costs more than the clipping of a 7-vector; the ufunc gives the same values.
_clip = np._core.umath.clip if hasattr(np, "_core") else np.core.umath.clip


def _as_slice(index: np.ndarray):
    """slice(a, b) when index is a run of consecutive integers, else the index array itself."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


@dataclass(frozen=True)
class PlantOptions:
    """Fidelity options of the plant; the defaults are noise-free and undelayed."""

    gravity_compensation: bool = True  # the robot compensates its own links (not the payload)
    q_noise_std: float = 0.0  # rad, encoder position noise
    dq_noise_std: float = 0.0  # rad/s, encoder velocity noise
    command_delay: bool = False  # apply the previous step's command (one-step delay)
    armature: float | None = None  # kg m^2 rotor inertia per joint; None keeps the model's

    def __post_init__(self):
        from ppc_gym.checks import number

        number(self.q_noise_std, "q_noise_std (rad)", low=0.0)
        number(self.dq_noise_std, "dq_noise_std (rad/s)", low=0.0)
        if self.armature is not None:
            number(self.armature, "armature (kg m^2)", low=0.0)


class Plant:
    """Closed-loop view of a MuJoCo arm: `step(tau)` applies a torque command for one physics step.

    Joints are the hinge joints driven by `motor` actuators (all of them by default, or the
    names given). Commanded torques are clipped to each actuator's ctrlrange (the effort limit)
    and `saturated` says which joints were clipped on the last step.
    """

    def __init__(self, model, joints: list[str] | None = None, options: PlantOptions | None = None,
                 seed: int | None = None):
        self.model = load_model(model) if not isinstance(model, mujoco.MjModel) else model
        self.data = mujoco.MjData(self.model)
        self.options = options or PlantOptions()
        self.dt = float(self.model.opt.timestep)
        self.actuators = self._find_actuators(joints)
        self.joint_ids = self.model.actuator_trnid[self.actuators, 0].copy()
        self.joint_names = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in self.joint_ids]
        self.qpos_adr = self.model.jnt_qposadr[self.joint_ids].copy()
        self.dof_adr = self.model.jnt_dofadr[self.joint_ids].copy()
        self.effort_limit = np.abs(self.model.actuator_ctrlrange[self.actuators]).min(axis=1)
        self._neg_effort_limit = -self.effort_limit
        # Slices instead of index arrays where the addresses are consecutive (the usual case):
        # basic indexing is the cheaper numpy path at every step.
        self._qpos_idx, self._dof_idx, self._ctrl_idx = (_as_slice(a) for a in
                                                         (self.qpos_adr, self.dof_adr, self.actuators))
        self.q_lower, self.q_upper = self.model.jnt_range[self.joint_ids].T.copy()
        self._robot_geom = self._robot_geom_mask()
        self._apply_options()
        self.rng = np.random.default_rng(seed)
        self.saturated = np.zeros(len(self.actuators), dtype=bool)
        self.contact = False
        self.payload_kg = 0.0
        self._tau_prev = np.zeros(len(self.actuators))

    @property
    def n(self) -> int:
        return len(self.actuators)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def _find_actuators(self, joints):
        m = self.model
        hinge_motors = [a for a in range(m.nu)
                        if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                        and m.jnt_type[m.actuator_trnid[a, 0]] == mujoco.mjtJoint.mjJNT_HINGE]
        by_joint = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator_trnid[a, 0]): a for a in hinge_motors}
        if joints is None:
            if not hinge_motors:
                raise ValueError("model has no hinge joint driven by an actuator")
            return np.array(hinge_motors)
        missing = [j for j in joints if j not in by_joint]
        if missing:
            raise ValueError(f"joints {missing} are not actuated hinge joints; actuated: {sorted(by_joint)}")
        return np.array([by_joint[j] for j in joints])

    def _robot_bodies(self) -> np.ndarray:
        """Bodies moved by the controlled joints (the arm and what it carries)."""
        return robot_bodies(self.model, self.joint_ids)

    def _robot_geom_mask(self) -> np.ndarray:
        return self._robot_bodies()[self.model.geom_bodyid]

    def _apply_options(self):
        m, o = self.model, self.options
        payload = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY)
        gravcomp = self._robot_bodies().astype(float) if o.gravity_compensation else np.zeros(m.nbody)
        if payload >= 0:
            gravcomp[payload] = 0.0  # the robot does not know its payload
        m.body_gravcomp[:] = gravcomp
        if o.armature is not None:
            m.dof_armature[self.dof_adr] = o.armature

    def reset(self, q0, dq0=None, payload_kg: float = 0.0, seed: int | None = None):
        """Put the arm at rest (or at dq0) in q0 with the given payload."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        mujoco.mj_resetData(self.model, self.data)
        set_payload(self.model, self.data, payload_kg)
        self.payload_kg = float(payload_kg)
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (self.n,):
            raise ValueError(f"q0 must have {self.n} entries (joints {self.joint_names}), got shape {q0.shape}")
        self.data.qpos[self.qpos_adr] = q0
        self.data.qvel[self.dof_adr] = 0.0 if dq0 is None else dq0
        mujoco.mj_forward(self.model, self.data)
        self.saturated[:] = False
        self.contact = False
        self._tau_prev[:] = 0.0

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """Encoder readings (q, dq), with noise when the options ask for it (fresh arrays)."""
        q = self.data.qpos[self._qpos_idx].copy()
        dq = self.data.qvel[self._dof_idx].copy()
        o = self.options
        if o.q_noise_std > 0:
            q += self.rng.normal(0.0, o.q_noise_std, self.n)
        if o.dq_noise_std > 0:
            dq += self.rng.normal(0.0, o.dq_noise_std, self.n)
        return q, dq

    def step(self, tau_cmd) -> np.ndarray:
        """Apply a torque command for one physics step; returns the torque actually applied."""
        tau_cmd = np.asarray(tau_cmd, dtype=float)
        if not all(map(math.isfinite, tau_cmd.tolist())):  # a Python loop beats isfinite().all() at n ~ 7
            raise ValueError(f"torque command must be finite, got {tau_cmd}")
        tau = _clip(tau_cmd, self._neg_effort_limit, self.effort_limit)
        np.not_equal(tau, tau_cmd, out=self.saturated)
        if self.options.command_delay:
            tau, self._tau_prev = self._tau_prev, tau
        self.data.ctrl[self._ctrl_idx] = tau
        mujoco.mj_step(self.model, self.data)
        self.contact = self._in_contact()
        return tau

    def _in_contact(self) -> bool:
        ncon = self.data.ncon
        if ncon == 0:
            return False
        geoms = self.data.contact.geom[:ncon]
        return bool(self._robot_geom[geoms].any())
