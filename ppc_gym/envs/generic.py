"""A Task for any MJCF arm, from the keyword arguments of PPCTracking-v0 (nothing about Baxter)."""

from __future__ import annotations

import warnings
from pathlib import Path

import mujoco
import numpy as np

from ppc_gym.checks import vector
from ppc_gym.envs.gains import DEFAULT_RANGES
from ppc_gym.planning.trajectory import Reference
from ppc_gym.plant import Plant
from ppc_gym.plant.model import has_payload_body, robot_bodies
from ppc_gym.tasks import W1_MIN, Task, task_from_dict


def _quiet_plant(path: str, joints=None) -> Plant:
    """A Plant for reading the arm (names, ranges, inertia): the env's own Plant, with its options, is
    the one that warns about a coarse physics step (once per make, and not where timestep_s fixes it)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="the model's physics timestep", category=UserWarning)
        return Plant(path, joints=joints)


def actuated_hinges(model_xml: str | Path) -> list[str]:
    """Names of every hinge joint driven by an actuator, in actuator order (Plant's default)."""
    plant = _quiet_plant(_model_path(model_xml))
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
    arrays, planned = ("t" in reference or "q_d" in reference), ("start" in reference or "goal" in reference)
    if arrays and planned:  # one of them would be ignored
        raise ValueError(
            "reference gives both ('t', 'q_d') and ('start', 'goal'): give the arrays to track or start/goal "
            f"to plan, not both; got keys {sorted(reference)}"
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
        if t[-1] > MAX_REFERENCE_S:  # t in milliseconds: a 3 s reference would run 3000 s
            raise ValueError(
                f"reference 't' must be in seconds and at most {MAX_REFERENCE_S:g} s long, got t[-1] = "
                f"{float(t[-1]):g} (milliseconds? divide t by 1000)"
            )
        spec = {"kind": "arrays", "t": t.tolist(), "q_d": q_d.tolist()}  # numbers checked by task_from_dict
        return spec, float(t[-1] - t[0]), {}
    if "start" in reference and "goal" in reference:
        extra = {k: v for k, v in reference.items() if k not in ("duration_s",)}
        for key in ("start", "goal"):  # a list, tuple or numpy array of n numbers
            if np.shape(extra[key]) != (n,):
                raise ValueError(f"reference {key} needs {n} joint values, got {np.shape(extra[key])}")
            extra[key] = vector(extra[key], f"reference {key} (rad)", n).tolist()
        duration = reference.get("duration_s", "auto")
        if not isinstance(duration, str) and isinstance(duration, (int, float)) and duration > MAX_REFERENCE_S:
            raise ValueError(
                f"reference duration_s must be in seconds, at most {MAX_REFERENCE_S:g}, got {duration!r} "
                "(milliseconds? divide by 1000)"
            )
        return {"kind": "planned"}, duration, extra
    raise ValueError(f"reference needs keys ('t', 'q_d') or ('start', 'goal'), got {sorted(reference)}")


MAX_REFERENCE_S = 600.0  # s: a longer reference is most likely t in milliseconds (600 000 control periods at 1 ms)
FULL_TURN = 2.0 * np.pi  # rad: an angle beyond it on an unlimited hinge is most likely in degrees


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
        for j in np.flatnonzero(~limited & (np.abs(q) > FULL_TURN).any(axis=0)):
            raise ValueError(
                f"{what} must be in radians, got {q[:, j][np.argmax(np.abs(q[:, j]))]:g} for the unlimited joint "
                f"{plant.joint_names[j]!r}, beyond a full turn (2 pi): degrees? (np.radians converts them)"
            )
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


def _joint_list(joints, path: str) -> list[str]:
    """joints as a list of names: None is every actuated hinge, one string is one joint."""
    if joints is None:
        return actuated_hinges(path)
    if isinstance(joints, str):
        return [joints]  # one joint, not its characters
    if isinstance(joints, np.ndarray):
        joints = joints.tolist()
    if not isinstance(joints, (list, tuple)):
        raise ValueError(f"joints must be a joint name or a list of joint names, got {joints!r}")
    bad = [j for j in joints if not isinstance(j, str)]
    if bad:
        raise ValueError(
            f"joints must be joint names (strings), not indices or other values, got {bad[0]!r} in joints "
            f"{list(joints)!r}; the actuated hinges of {Path(path).name} are {actuated_hinges(path)}"
        )
    return list(joints)


def _name(m: mujoco.MjModel, kind, i: int) -> str:
    return mujoco.mj_id2name(m, kind, i) or f"#{i}"


def _check_couplings(plant: Plant) -> None:
    """No active equality constraint and no limited tendon acting on the controlled joints or the links
    they move: the law controls each joint alone and would meet a constraint force it does not know
    (an episode that ends by 'domain' with nothing saying why)."""
    m, J = plant.model, mujoco.mjtObj
    controlled = set(int(j) for j in plant.joint_ids)
    moving = robot_bodies(m, plant.joint_ids)

    def body_of(objtype, objid) -> int:
        return int(m.site_bodyid[objid]) if objtype == J.mjOBJ_SITE else int(objid)

    def tendon_acts(t: int) -> bool:
        for k in range(m.tendon_adr[t], m.tendon_adr[t] + m.tendon_num[t]):
            kind, obj = m.wrap_type[k], m.wrap_objid[k]
            if kind == mujoco.mjtWrap.mjWRAP_JOINT and int(obj) in controlled:
                return True
            if kind == mujoco.mjtWrap.mjWRAP_SITE and moving[m.site_bodyid[obj]]:
                return True
        return False

    found = []
    for e in range(m.neq):
        if not m.eq_active0[e]:
            continue
        kind, a, b = mujoco.mjtEq(m.eq_type[e]), int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
        if kind == mujoco.mjtEq.mjEQ_JOINT:
            acts = a in controlled or b in controlled
        elif kind in (mujoco.mjtEq.mjEQ_CONNECT, mujoco.mjtEq.mjEQ_WELD):
            objtype = m.eq_objtype[e]
            acts = bool(moving[body_of(objtype, a)] or (b >= 0 and moving[body_of(objtype, b)]))
        elif kind == mujoco.mjtEq.mjEQ_TENDON:
            acts = tendon_acts(a) or (b >= 0 and tendon_acts(b))
        else:
            acts = False
        if acts:
            found.append(f"equality constraint {_name(m, J.mjOBJ_EQUALITY, e)!r} ({kind.name[5:].lower()})")
    found += [
        f"limited tendon {_name(m, J.mjOBJ_TENDON, t)!r}"
        for t in range(m.ntendon)
        if m.tendon_limited[t] and tendon_acts(t)
    ]
    if found:
        raise ValueError(
            f"model_xml: {', '.join(found)} couples the controlled joints {plant.joint_names}, which the "
            "law (one joint at a time) does not support: remove it from the MJCF, or leave its joints out "
            "with joints=[...]"
        )


def passive_joint_names(plant: Plant) -> list[str]:
    """Joints without an actuator that move the controlled links: above a controlled joint (a passive
    shoulder, a slide of a planar base) or among the links it moves (a limp ball joint)."""
    m = plant.model
    actuated = {int(m.actuator_trnid[a, 0]) for a in range(m.nu) if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}
    moving = robot_bodies(m, plant.joint_ids)
    above = np.zeros(m.nbody, dtype=bool)
    for j in plant.joint_ids:
        body = int(m.body_parentid[m.jnt_bodyid[j]])
        while body:
            above[body] = True
            body = int(m.body_parentid[body])
    controlled = set(int(j) for j in plant.joint_ids)
    return [
        _name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        for j in range(m.njnt)
        if j not in controlled and j not in actuated and (moving[m.jnt_bodyid[j]] or above[m.jnt_bodyid[j]])
    ]


def _check_passive(plant: Plant, keep: bool) -> None:
    found = passive_joint_names(plant)
    if found and not keep:
        raise ValueError(
            f"model_xml has joints without an actuator that move the controlled links: {found} (a passive "
            "joint or a floating base of slide/hinge joints); the law does not control them. Give them an "
            "actuator, lock them in the MJCF, or pass passive_joints=True to simulate them (clearance "
            "then from MuJoCo's distances of the simulated state)"
        )


def generic_task(
    model_xml,
    reference,
    joints=None,
    w1=None,
    env_id: str = "PPCTracking-v0",
    speed_limit=None,
    passive_joints: bool = False,
) -> Task:
    """The Task of PPCTracking-v0: model, controlled joints, reference and bounds."""
    path = _model_path(model_xml)
    joints = _joint_list(joints, path)
    if not joints:
        raise ValueError(f"joints must name at least one actuated hinge joint of {path} (or be None: all), got []")
    plant = _quiet_plant(path, joints)  # names every joint that is not an actuated hinge or not a motor
    _check_couplings(plant)
    _check_passive(plant, passive_joints)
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
