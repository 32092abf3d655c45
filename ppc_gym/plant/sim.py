"""A torque-controlled arm as the real robot behaves: 1 kHz, own-link gravity compensation,
saturation at the effort limits, encoder measurements (optional noise and one-step delay)."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import mujoco
import numpy as np

from ppc_gym.checks import DQ_NOISE_MAX, Q_NOISE_MAX, number  # an encoder noisier than these measures nothing
from ppc_gym.data import data_file
from ppc_gym.plant.model import PAYLOAD_BODY, load_model, robot_bodies, set_payload


def _clip(x, low, high):
    """np.clip's values (NaN and -0.0 included) through public ufuncs: np.clip's Python wrapper costs
    more than the clipping of a 7-vector."""
    return np.minimum(np.maximum(x, low), high)


def _as_slice(index: np.ndarray):
    """slice(a, b) when index is a run of consecutive integers, else the index array itself."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


MAX_PHYSICS_STEP_S = 0.002  # s: coarser steps integrate the law's stiff feedback near its bounds poorly


def _control_period(physics_dt: float, control_period_s: float | None) -> tuple[int, float]:
    """(physics substeps per law update, control period in s); warns on a coarse physics step."""
    if physics_dt > MAX_PHYSICS_STEP_S:
        warnings.warn(
            f"the model's physics timestep is {physics_dt * 1e3:g} ms, coarser than "
            f"{MAX_PHYSICS_STEP_S * 1e3:g} ms: the PPC law's feedback stiffens near its bounds and a coarse "
            "step can leave the law's domain. Give PlantOptions(timestep_s=0.001, control_period_s=...) "
            "to simulate finer (the law may still update more slowly)",
            UserWarning,
            stacklevel=3,
        )
    if control_period_s is None:
        return 1, physics_dt
    substeps = round(control_period_s / physics_dt)
    if substeps < 1 or abs(substeps * physics_dt - control_period_s) > 1e-9 * control_period_s:
        raise ValueError(
            f"control_period_s must be a whole multiple (>= 1) of the physics timestep "
            f"{physics_dt:g} s, got {control_period_s!r}"
        )
    return int(substeps), float(control_period_s)


ACCEPTED_ACTUATORS = (
    "<motor>, or <general> with gaintype 'fixed' (gain > 0), biastype 'none' and dyntype 'none' "
    "(torque = gear * gain * ctrl)"
)


def _actuator_name(m: mujoco.MjModel, a: int) -> str:
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"#{a}"


def _check_torque_motor(m: mujoco.MjModel, a: int) -> None:
    """A plain torque source: force = gain * ctrl, no bias (position/velocity servos have one),
    no activation dynamics. Anything else applies its own feedback law on top of the PPC law."""
    problems = []
    if m.actuator_dyntype[a] != mujoco.mjtDyn.mjDYN_NONE:
        problems.append(f"dyntype {mujoco.mjtDyn(m.actuator_dyntype[a]).name[6:].lower()!r}")
    if m.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED:
        problems.append(f"gaintype {mujoco.mjtGain(m.actuator_gaintype[a]).name[7:].lower()!r}")
    elif not m.actuator_gainprm[a, 0] > 0:
        problems.append(f"gain {m.actuator_gainprm[a, 0]:g}")
    if m.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_NONE:
        kind = (
            "a bias force"
            if m.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_AFFINE
            else "a position servo (kp)"
            if m.actuator_biasprm[a, 1] != 0
            else "a velocity servo (kv)"
            if m.actuator_biasprm[a, 2] != 0
            else "a bias force"
        )
        problems.append(f"biastype {mujoco.mjtBias(m.actuator_biastype[a]).name[7:].lower()!r}, {kind}")
    if m.actuator_gear[a, 0] == 0:
        problems.append("gear 0")
    if problems:
        joint = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator_trnid[a, 0])
        raise ValueError(
            f"actuator {_actuator_name(m, a)!r} on joint {joint!r} is not a torque motor "
            f"({'; '.join(problems)}); accepted: {ACCEPTED_ACTUATORS}. Leave its joint out "
            "with joints=[...] or make it a <motor>"
        )


def _torque_per_ctrl(m: mujoco.MjModel, a: int) -> float:
    return float(m.actuator_gear[a, 0] * m.actuator_gainprm[a, 0])


def _effort_limit(m: mujoco.MjModel, a: int, torque_per_ctrl: float) -> float:
    """Largest |joint torque| the actuator can apply in both directions: ctrlrange x gear x gain,
    forcerange x gear and the joint's actuatorfrcrange, each where MuJoCo limits it."""
    low, high = -math.inf, math.inf
    joint = m.actuator_trnid[a, 0]
    ranges = [
        (m.actuator_ctrllimited[a], torque_per_ctrl * m.actuator_ctrlrange[a]),
        (m.actuator_forcelimited[a], m.actuator_gear[a, 0] * m.actuator_forcerange[a]),
        (m.jnt_actfrclimited[joint], m.jnt_actfrcrange[joint]),
    ]
    for limited, bounds in ranges:
        if limited:
            low, high = max(low, float(bounds.min())), min(high, float(bounds.max()))
    limit = min(-low, high)
    name = _actuator_name(m, a)
    if not math.isfinite(limit):
        raise ValueError(
            f"actuator {name!r} has no effort limit: give it ctrlrange (or forcerange), or its joint "
            "actuatorfrcrange, so that the law knows the torque it can apply"
        )
    if not limit > 0:
        raise ValueError(
            f"actuator {name!r} cannot apply torque of both signs: its limits allow joint torques in "
            f"[{low:g}, {high:g}] N m; the ranges must contain 0 inside them"
        )
    return limit


def _drives_a_hinge(m: mujoco.MjModel, a: int) -> bool:
    return bool(
        m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        and m.jnt_type[m.actuator_trnid[a, 0]] == mujoco.mjtJoint.mjJNT_HINGE
    )


def _joint_kind(m: mujoco.MjModel, j: int) -> str:
    return mujoco.mjtJoint(m.jnt_type[j]).name[6:].lower()


def _what_it_drives(m: mujoco.MjModel, a: int) -> str:
    """'actuator NAME drives ...': what an actuator that is not on a hinge joint transmits to."""
    trn = mujoco.mjtTrn(m.actuator_trntype[a])
    target = m.actuator_trnid[a, 0]
    if trn == mujoco.mjtTrn.mjTRN_JOINT:
        joint = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, target)
        return f"actuator {_actuator_name(m, a)!r} drives the {_joint_kind(m, target)} joint {joint!r}"
    return f"actuator {_actuator_name(m, a)!r} has a {trn.name[6:].lower()} transmission, not a joint"


def _why_not(m: mujoco.MjModel, name: str) -> str:
    """Why joint `name` cannot be controlled: missing, not a hinge, or no actuator on it."""
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
    if j < 0:
        return f"{name!r} is not a joint of the model"
    if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
        return f"{name!r} is a {_joint_kind(m, j)} joint"
    return f"{name!r} has no actuator with a joint transmission"


def _check_fixed_base(m: mujoco.MjModel, joint_ids) -> None:
    """The arm hangs from the world: a free joint above a controlled joint is a floating base, which
    the law (joint torques, gravity compensation of the links) does not model."""
    for j in joint_ids:
        body = int(m.jnt_bodyid[j])
        while body:
            for k in range(m.body_jntadr[body], m.body_jntadr[body] + m.body_jntnum[body]):
                if m.jnt_type[k] == mujoco.mjtJoint.mjJNT_FREE:
                    joint = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, k) or f"#{k}"
                    raise ValueError(
                        f"joint {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)!r} sits on a floating base "
                        f"(free joint {joint!r} above it), which is not supported: fix the arm's base to the world"
                    )
            body = int(m.body_parentid[body])


MAX_COMMAND_DELAY = 10  # control periods


@dataclass(frozen=True)
class PlantOptions:
    """Fidelity options of the plant; the defaults are noise-free and undelayed."""

    gravity_compensation: bool = True  # the robot compensates its own links (not the payload)
    q_noise_std: float = 0.0  # rad, encoder position noise
    dq_noise_std: float = 0.0  # rad/s, encoder velocity noise
    command_delay: int = 0  # control periods by which a command reaches the arm (True: 1, the one-step delay)
    armature: float | None = None  # kg m^2 rotor inertia per joint; None keeps the model's
    damping: float | None = None  # N m s/rad viscous friction per controlled joint; None keeps the model's
    frictionloss: float | None = None  # N m dry friction per controlled joint; None keeps the model's
    # Model mismatch: the arm's link masses and inertias times this, while the robot's own gravity
    # compensation stays the nominal model's (a real robot compensates from its nominal URDF).
    link_mass_scale: float = 1.0
    timestep_s: float | None = None  # s, physics step; None keeps the model's <option timestep>
    control_period_s: float | None = None  # s, law update period (a whole number of physics steps); None: one

    def __post_init__(self):
        delay = self.command_delay  # true/false (earlier records' one-step delay) or a count of periods
        if not (isinstance(delay, (bool, int, np.integer)) and 0 <= delay <= MAX_COMMAND_DELAY):
            raise ValueError(
                f"command_delay must be a whole number of control periods in [0, {MAX_COMMAND_DELAY}] "
                f"(or true/false), got {delay!r}"
            )
        object.__setattr__(self, "command_delay", int(delay))
        for name, unit in (("armature", "kg m^2"), ("damping", "N m s/rad"), ("frictionloss", "N m")):
            if getattr(self, name) is not None:
                number(getattr(self, name), f"{name} ({unit})", low=0.0)
        number(self.link_mass_scale, "link_mass_scale", low=0.1, high=10.0)
        for name in ("timestep_s", "control_period_s"):
            if getattr(self, name) is not None:
                number(getattr(self, name), f"{name} (s)", low=0.0, low_open=True)

        number(self.q_noise_std, "q_noise_std (rad)", low=0.0, high=Q_NOISE_MAX)
        number(self.dq_noise_std, "dq_noise_std (rad/s)", low=0.0, high=DQ_NOISE_MAX)


def _with_gravcomp(model: mujoco.MjModel, source) -> mujoco.MjModel:
    """The model recompiled with body gravcomp switched on: MuJoCo applies body_gravcomp only in a
    model compiled with some gravcomp body (ngravcomp > 0), so setting it later on a model whose MJCF
    has none (most arms but Baxter's) would silently compensate nothing. _apply_options then sets the
    exact bodies."""
    if isinstance(source, mujoco.MjModel):
        return model  # no MJCF to recompile: Plant._apply_options warns where gravity acts on the joints
    spec = mujoco.MjSpec.from_file(str(data_file("assets", source)))
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    return spec.compile()


class Plant:
    """Closed-loop view of a MuJoCo arm: `step(tau)` applies a torque command for one control period.

    The control period `dt` (the law's update period, the grid of references and traces) is
    `substeps` physics steps of `physics_dt` (the model's timestep, or `PlantOptions.timestep_s`);
    by default one. The command is held over the substeps and `contact` says whether any of them
    touched. A physics step coarser than MAX_PHYSICS_STEP_S draws a warning.

    Joints are the hinge joints driven by `motor` actuators (all of them by default, or the
    names given). Commands are joint torques (N m): the actuator's ctrl is tau / (gear * gain),
    as MuJoCo applies gear * gain * ctrl. The effort limit of a joint is the symmetric part of the
    torque range that the actuator's ctrlrange, forcerange and its joint's actuatorfrcrange allow
    (each where limited); commands are clipped to it and `saturated` says which joints were
    clipped on the last step. Actuators with their own feedback (position, velocity, any bias or
    activation dynamics) are rejected: they would fight the law.
    """

    def __init__(
        self, model, joints: list[str] | None = None, options: PlantOptions | None = None, seed: int | None = None
    ):
        self.options = options or PlantOptions()
        self.model = load_model(model) if not isinstance(model, mujoco.MjModel) else model
        if self.options.gravity_compensation and self.model.ngravcomp == 0:
            self.model = _with_gravcomp(self.model, model)
        self.data = mujoco.MjData(self.model)
        if self.options.timestep_s is not None:
            self.model.opt.timestep = self.options.timestep_s
        self.physics_dt = float(self.model.opt.timestep)
        self.substeps, self.dt = _control_period(self.physics_dt, self.options.control_period_s)
        self.actuators = self._find_actuators(joints)
        self.joint_ids = self.model.actuator_trnid[self.actuators, 0].copy()
        self.joint_names = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in self.joint_ids]
        self.qpos_adr = self.model.jnt_qposadr[self.joint_ids].copy()
        self.dof_adr = self.model.jnt_dofadr[self.joint_ids].copy()
        # The law works in joint torque; MuJoCo applies torque = gear * gain * ctrl (a plain motor).
        self.torque_per_ctrl = np.array([_torque_per_ctrl(self.model, a) for a in self.actuators])
        self.effort_limit = np.array(
            [_effort_limit(self.model, a, k) for a, k in zip(self.actuators, self.torque_per_ctrl)]
        )
        self._neg_effort_limit = -self.effort_limit
        self._geared = bool(np.any(self.torque_per_ctrl != 1.0))  # else ctrl is the torque itself
        # Slices instead of index arrays where the addresses are consecutive (the usual case):
        # basic indexing is the cheaper numpy path at every step.
        self._qpos_idx, self._dof_idx, self._ctrl_idx = (
            _as_slice(a) for a in (self.qpos_adr, self.dof_adr, self.actuators)
        )
        self.q_lower, self.q_upper = self.model.jnt_range[self.joint_ids].T.copy()
        self._robot_geom = self._robot_geom_mask()
        self._apply_options()
        self.rng = np.random.default_rng(seed)
        self.saturated = np.zeros(len(self.actuators), dtype=bool)
        self.contact = False
        self.payload_kg = 0.0
        # the commands on their way to the arm, oldest first (one row per period of command delay)
        self._tau_prev = np.zeros((max(self.options.command_delay, 1), len(self.actuators)))

    @property
    def n(self) -> int:
        return len(self.actuators)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def _find_actuators(self, joints):
        m = self.model
        hinge_motors = [a for a in range(m.nu) if _drives_a_hinge(m, a)]
        by_joint: dict[str, list[int]] = {}
        for a in hinge_motors:
            by_joint.setdefault(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator_trnid[a, 0]), []).append(a)
        if joints is None:
            if m.nu == 0:
                raise ValueError("model has no actuators: the law needs hinge joints driven by torque actuators")
            others = [_what_it_drives(m, a) for a in range(m.nu) if not _drives_a_hinge(m, a)]
            if others:  # all actuators by default: one the law cannot drive would be left limp, unsaid
                raise ValueError(
                    f"the law drives hinge joints only, but {'; '.join(others)}; name the hinge joints "
                    f"to control with joints=[...] (actuated hinges: {list(by_joint)})"
                )
            joints = list(by_joint)
        else:
            joints = list(joints)
            missing = [j for j in joints if j not in by_joint]
            if missing:
                raise ValueError(
                    f"joints {missing} are not actuated hinge joints ({'; '.join(_why_not(m, j) for j in missing)}); "
                    f"actuated: {sorted(by_joint)}"
                )
            repeated = sorted({j for j in joints if joints.count(j) > 1})
            if repeated:
                raise ValueError(f"joints must name each joint once, got {repeated} more than once in {joints}")
        _check_fixed_base(m, [m.actuator_trnid[by_joint[j][0], 0] for j in joints])
        shared = {j: [_actuator_name(m, a) for a in by_joint[j]] for j in joints if len(by_joint[j]) > 1}
        if shared:
            raise ValueError(f"each joint must be driven by one actuator; driven by several: {shared}")
        actuators = [by_joint[j][0] for j in joints]
        for a in actuators:
            _check_torque_motor(m, a)
        return np.array(actuators)

    def _robot_bodies(self) -> np.ndarray:
        """Bodies moved by the controlled joints (the arm and what it carries)."""
        return robot_bodies(self.model, self.joint_ids)

    def _robot_geom_mask(self) -> np.ndarray:
        return self._robot_bodies()[self.model.geom_bodyid]

    def _apply_options(self):
        m, o = self.model, self.options
        payload = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY)
        links = self._robot_bodies()
        if payload >= 0:
            links[payload] = False  # the robot does not know its payload
        gravcomp = links.astype(float) if o.gravity_compensation else np.zeros(m.nbody)
        if o.link_mass_scale != 1.0:  # the true arm differs; its gravity compensation is the nominal model's
            m.body_mass[links] *= o.link_mass_scale
            m.body_inertia[links] *= o.link_mass_scale
            gravcomp[links] /= o.link_mass_scale
        m.body_gravcomp[:] = gravcomp
        if gravcomp.any() and m.ngravcomp == 0 and self._gravity_acts():
            warnings.warn(
                "the given MjModel was compiled without gravcomp bodies, so MuJoCo applies no gravity "
                "compensation to it; pass the MJCF path, or set gravcomp on its arm bodies",
                stacklevel=3,
            )
        for field, values in (
            ("armature", m.dof_armature),
            ("damping", m.dof_damping),
            ("frictionloss", m.dof_frictionloss),
        ):
            if getattr(o, field) is not None:
                values[self.dof_adr] = getattr(o, field)
        if o.link_mass_scale != 1.0:
            mujoco.mj_setConst(m, mujoco.MjData(m))

    def _gravity_acts(self) -> bool:
        """Whether some controlled hinge's axis (at the model's reference pose) is not along gravity."""
        data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, data)
        gravity = self.model.opt.gravity
        return bool(np.any(np.linalg.norm(np.cross(data.xaxis[self.joint_ids], gravity), axis=1) > 1e-9))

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

    def change_payload(self, payload_kg: float) -> None:
        """The payload's mass changes now, in the middle of a run (a grasp or a release): the payload body
        gets the mass with its consistent inertia before the next physics step, and the model's derived
        constants are recomputed on a scratch MjData, so that the run's state (positions, velocities, the
        commands under way) is untouched. The robot's gravity compensation still does not know it."""
        if getattr(self, "_scratch", None) is None:
            self._scratch = mujoco.MjData(self.model)
        set_payload(self.model, self._scratch, payload_kg)
        self.payload_kg = float(payload_kg)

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

    def step(self, tau_cmd, advance: bool = True) -> np.ndarray:
        """Apply a joint-torque command for one control period (`substeps` physics steps); returns
        the torque actually applied.

        advance=False (a run's last sample, ClosedLoop.step): the command is clipped, delayed and set
        on the actuators as for a step, but no physics runs, so nothing past the reference is
        simulated; `contact` is then the contact of the state now, by mj_forward's collision
        detection (the contacts mj_step's own forward pass finds at that state before it integrates,
        with MuJoCo's Euler and implicit integrators: what `contact` reports after a one-substep step)."""
        tau_cmd = np.asarray(tau_cmd, dtype=float)
        if not all(map(math.isfinite, tau_cmd.tolist())):  # a Python loop beats isfinite().all() at n ~ 7
            raise ValueError(f"torque command must be finite, got {tau_cmd}")
        tau = _clip(tau_cmd, self._neg_effort_limit, self.effort_limit)
        np.not_equal(tau, tau_cmd, out=self.saturated)
        if self.options.command_delay:
            pending = self._tau_prev
            arriving = pending[0].copy()
            pending[:-1] = pending[1:]
            pending[-1] = tau
            tau = arriving
        self.data.ctrl[self._ctrl_idx] = tau / self.torque_per_ctrl if self._geared else tau
        if not advance:
            mujoco.mj_forward(self.model, self.data)
            self.contact = self._in_contact()
            return tau
        if self.substeps == 1:
            mujoco.mj_step(self.model, self.data)
            self.contact = self._in_contact()
            return tau
        contact = False
        for _ in range(self.substeps):  # zero-order hold: the command is held over the substeps
            mujoco.mj_step(self.model, self.data)
            contact = self._in_contact() or contact
        self.contact = contact
        return tau

    def _in_contact(self) -> bool:
        ncon = self.data.ncon
        if ncon == 0:
            return False
        geoms = self.data.contact.geom[:ncon]
        return bool(self._robot_geom[geoms].any())
