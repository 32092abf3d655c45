"""A Task for any MJCF arm, from the keyword arguments of PPCTracking-v0 (nothing about Baxter)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from ppc_gym.checks import vector
from ppc_gym.envs.gains import DEFAULT_RANGES
from ppc_gym.planning.trajectory import Reference
from ppc_gym.plant import Plant
from ppc_gym.plant.model import has_payload_body
from ppc_gym.tasks import W1_MIN, Task, task_from_dict


def actuated_hinges(model_xml: str | Path) -> list[str]:
    """Names of every hinge joint driven by an actuator, in actuator order (Plant's default)."""
    plant = Plant(_model_path(model_xml))
    return list(plant.joint_names)


def _model_path(model_xml) -> str:
    if model_xml is None:
        raise ValueError(
            "PPCTracking-v0 needs model_xml=PATH (an MJCF arm with hinge joints driven by torque actuators)"
        )
    path = Path(model_xml)
    if not path.exists():
        raise ValueError(f"model_xml {str(path)!r} does not exist")
    try:
        mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise ValueError(f"model_xml {str(path)!r} is not a loadable MJCF model: {exc}") from None
    return str(path.resolve())


def _reference_spec(reference, n: int) -> tuple[dict, float | str, dict]:
    """(task reference spec, duration, planning extras) from the reference kwarg."""
    if isinstance(reference, Reference):
        reference = {"t": reference.t, "q_d": reference.q}
    if not isinstance(reference, dict):
        raise ValueError(
            "reference must be a dict with arrays 't' and 'q_d', or with 'start' and 'goal' "
            f"to plan, got {type(reference).__name__}"
        )
    if "t" in reference and "q_d" in reference:
        t = vector(reference["t"], "reference 't' (s)")
        q_d = np.asarray(reference["q_d"], dtype=object)
        if q_d.ndim != 2 or q_d.shape[1] != n:
            raise ValueError(f"reference q_d must have shape (N, {n}) (one column per joint), got {q_d.shape}")
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f"reference t must have shape (N,) with N >= 2, got {t.shape}")
        if np.any(np.diff(t) <= 0):
            raise ValueError(f"reference 't' must increase strictly, got {t.tolist()[:8]}{'...' if t.size > 8 else ''}")
        if t[0] != 0.0:  # the run starts at t = 0 from rest at q_d(0): a later start would be read as 0
            raise ValueError(
                f"reference 't' must start at 0 s (the run starts at t = 0 at q_d[0]), got t[0] = {float(t[0])!r}"
            )
        spec = {"kind": "arrays", "t": t.tolist(), "q_d": q_d.tolist()}  # numbers checked by task_from_dict
        return spec, float(t[-1] - t[0]), {}
    if "start" in reference and "goal" in reference:
        extra = {k: v for k, v in reference.items() if k not in ("duration_s",)}
        for key in ("start", "goal"):
            if np.shape(extra[key]) != (n,):
                raise ValueError(f"reference {key} needs {n} joint values, got {np.shape(extra[key])}")
        return {"kind": "planned"}, reference.get("duration_s", "auto"), extra
    raise ValueError(f"reference needs keys ('t', 'q_d') or ('start', 'goal'), got {sorted(reference)}")


def _check_joint_range(plant: Plant, spec: dict, extra: dict) -> None:
    """The reference's points (or start and goal) inside the range of every limited joint."""
    limited = plant.model.jnt_limited[plant.joint_ids].astype(bool)
    given = (
        {"reference q_d": spec["q_d"]}
        if spec["kind"] == "arrays"
        else {f"reference {key}": [extra[key]] for key in ("start", "goal")}
    )
    for what, values in given.items():
        try:
            q = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            continue  # not numbers: task_from_dict names the entries
        if not np.isfinite(q).all():
            continue  # task_from_dict names the non-finite entries
        outside = limited & ((q < plant.q_lower).any(axis=0) | (q > plant.q_upper).any(axis=0))
        for j in np.flatnonzero(outside):
            raise ValueError(
                f"{what} leaves the range of joint {plant.joint_names[j]!r}: it spans "
                f"[{q[:, j].min():g}, {q[:, j].max():g}] rad, the joint allows "
                f"[{plant.q_lower[j]:g}, {plant.q_upper[j]:g}] rad"
            )


def _w1(w1, n: int, planned: bool):
    if w1 is None or (isinstance(w1, str) and w1 == "search"):
        if not planned:
            raise ValueError(
                "w1 is needed with a reference given as arrays: give w1=[...] (rad, one per joint), "
                "or give reference start/goal so that the bounds are searched from the scene"
            )
        return "search"
    return vector(w1, "w1 (rad)", n, low=W1_MIN, broadcast=True).tolist()


def generic_task(model_xml, reference, joints=None, w1=None, env_id: str = "PPCTracking-v0", speed_limit=None) -> Task:
    """The Task of PPCTracking-v0: model, controlled joints, reference and bounds."""
    path = _model_path(model_xml)
    joints = list(joints) if joints is not None else actuated_hinges(path)
    if not joints:
        raise ValueError(f"joints must name at least one actuated hinge joint of {path} (or be None: all), got []")
    plant = Plant(path, joints=joints)  # names every joint that is not an actuated hinge or not a motor
    spec, duration, extra = _reference_spec(reference, len(joints))
    _check_joint_range(plant, spec, extra)
    planned = spec["kind"] == "planned"
    if planned:
        extra = {"scene": path, **extra}  # the model is its own scene: its non-arm geoms are the obstacles
    raw = {
        "id": env_id,
        "model": path,
        "joints": joints,
        "duration_s": duration,
        "reference": spec,
        "w1": _w1(w1, len(joints), planned),
        **extra,
    }
    if not has_payload_body(plant.model):  # an arm without a payload body carries none (no rated payload otherwise)
        raw["max_payload_kg"] = 0.0
    if speed_limit is not None:
        raw["speed_limit"] = vector(
            speed_limit, "speed_limit (rad/s)", len(joints), low=0.0, low_open=True, broadcast=True
        ).tolist()
    return task_from_dict(raw, f"{env_id} kwargs")


# ----- default gains that fit the arm (docs/arms.md, "Default gains") ----------------------------------
TORQUE_FRACTION = 1.0  # rho: the linearised law spends rho * effort limit at |e| = w1
DAMPING_RATIO = 1.0  # zeta of the linearised joint: no overshoot toward the bound
STEP_FRACTION = 0.1  # kappa: omega * control period, well inside the sampled loop's stability limit
STEP_FRACTION_MAX = 0.25  # kappa's ceiling where joint damping asks for more velocity feedback
DAMPING_SHARE = 0.2  # b / K_d: the joint's damping adds this share to the lag of a moving reference
FRICTION_SHARE = 0.2  # d / (K_d a): a held torque d (dry friction, uncompensated gravity) adds this to chi
RANGE_FACTORS = {g: (high / low) ** 0.5 for g, (low, high) in DEFAULT_RANGES.items()}  # as wide as Baxter's


def joint_inertia(plant: Plant, q0) -> tuple[np.ndarray, np.ndarray]:
    """(M_jj, 1 / (M^-1)_jj) of the controlled joints at pose q0 (kg m^2, armature included): the
    inertia each joint feels with the others held, and with the others free (the smaller)."""
    model = plant.model
    data = mujoco.MjData(model)
    data.qpos[plant.qpos_adr] = q0
    mujoco.mj_forward(model, data)
    mass = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    held = np.diag(mass)[plant.dof_adr]
    free = 1.0 / np.diag(np.linalg.inv(mass))[plant.dof_adr]
    return held, free


def joint_losses(plant: Plant, q0) -> tuple[np.ndarray, np.ndarray]:
    """(b, d) of the controlled joints: the viscous damping b (N m s/rad, MuJoCo's dof_damping) and the
    torque d (N m) the law must hold at rest: the dry friction (dof_frictionloss) plus the gravity on the
    joint at q0 that the robot does not compensate (all of it with gravity_compensation=False)."""
    model = plant.model
    data = mujoco.MjData(model)
    data.qpos[plant.qpos_adr] = q0
    mujoco.mj_forward(model, data)
    gravity = data.qfrc_bias[plant.dof_adr] - data.qfrc_gravcomp[plant.dof_adr]  # at rest: gravity alone
    damping = model.dof_damping[plant.dof_adr].astype(float)
    return damping, model.dof_frictionloss[plant.dof_adr] + np.abs(gravity)


def arm_gains(plant: Plant, w1, q0) -> dict[str, np.ndarray]:
    """The law's gains (a, c, w2 per joint) that fit this arm, from its effort limits, its inertia at
    q0 (armature included), its joint damping, dry friction and uncompensated gravity, the bounds w1
    and the control period, by linearising the law about e = 0:
    tau ~ -K_d (dq + a' e), K_d = pi c / (2 w2^2), a' = pi a / (2 w1), so K_p = K_d a'.

    Moving at v against damping b and a held torque d, the law settles at chi = ((1 + b / K_d) v + d / K_d) / a:
    K_d is raised to b / DAMPING_SHARE and K_p to (pi / 2) d / (w1 FRICTION_SHARE) where the effort limit
    and the sampled loop (STEP_FRACTION_MAX) allow, so that a reference at a / 2 lags as on an arm without them."""
    w1 = np.asarray(w1, dtype=float)
    held, free = joint_inertia(plant, q0)
    b, d = joint_losses(plant, q0)
    stiffness = TORQUE_FRACTION * plant.effort_limit / w1  # K_p: rho * tau_max at |e| = w1
    # the sampled loop: K_d h / (free inertia) <= 2 zeta kappa, the others moving with the joint
    omega = np.minimum(np.sqrt(stiffness / held), STEP_FRACTION * free / (held * plant.dt))
    damping = 2.0 * DAMPING_RATIO * held * omega  # K_d
    spring = damping * omega / (2.0 * DAMPING_RATIO)  # K_p = K_d a', a' = omega / (2 zeta)
    # damping b: K_d >= b / DAMPING_SHARE, within a looser sampled-loop cap (MuJoCo integrates b implicitly)
    cap = 2.0 * DAMPING_RATIO * STEP_FRACTION_MAX * (free + b * plant.dt) / plant.dt
    raised = np.clip(b / DAMPING_SHARE, damping, np.maximum(cap, damping))
    spring = np.minimum(spring * raised / damping, np.maximum(stiffness, spring))  # a' kept where the effort allows
    damping = raised
    # held torque d: K_p >= (pi / 2) d / (w1 FRICTION_SHARE), within the effort limit
    spring = np.clip(0.5 * np.pi * d / (w1 * FRICTION_SHARE), spring, np.maximum(stiffness, spring))
    a = spring / damping * 2.0 * w1 / np.pi  # a' = K_p / K_d
    w2 = np.pi * plant.effort_limit / (4.0 * damping)  # the law's torque is tau_max at |lambda2| = w2 / 2
    c = 2.0 * damping * w2**2 / np.pi
    return {"a": a, "c": c, "w2": w2}


def arm_ranges(gains: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Action ranges centred (on the log scale) on the given gains, as wide as DEFAULT_RANGES: the
    zero action is these gains."""
    return {g: np.stack([v / RANGE_FACTORS[g], v * RANGE_FACTORS[g]], axis=1) for g, v in gains.items()}
