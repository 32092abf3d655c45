"""Loading MJCF models and changing the payload at the hand."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

from ppc_gym.data import data_file

PAYLOAD_BODY = "payload"
PAYLOAD_RADIUS = 0.04  # m: the payload is a solid sphere of this radius


def load_model(path: str | Path) -> mujoco.MjModel:
    """MjModel from an MJCF path; a bare name is looked up in the assets folder."""
    return mujoco.MjModel.from_xml_path(str(data_file("assets", path)))


def robot_bodies(model: mujoco.MjModel, joint_ids) -> np.ndarray:
    """Bodies moved by the given joints (their bodies and every descendant), a mask over bodies."""
    moving = np.zeros(model.nbody, dtype=bool)
    moving[model.jnt_bodyid[np.asarray(joint_ids, dtype=int)]] = True
    for b in range(1, model.nbody):  # MuJoCo orders parents before children
        moving[b] |= moving[model.body_parentid[b]]
    return moving


def payload_inertia(mass_kg: float, radius: float = PAYLOAD_RADIUS) -> np.ndarray:
    """Principal inertia of a solid sphere, kg m^2."""
    return np.full(3, 0.4 * mass_kg * radius**2)


def has_payload_body(model: mujoco.MjModel) -> bool:
    """Whether the model can carry a payload (it has a body named PAYLOAD_BODY)."""
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY) >= 0


def set_payload(model: mujoco.MjModel, data: mujoco.MjData, mass_kg: float, max_kg: float = math.inf) -> None:
    """Give the payload body `mass_kg` with a consistent inertia and update derived constants (an
    arm's rated payload, `max_kg`, is its task's `max_payload_kg`)."""
    mass_kg = float(mass_kg)
    if not np.isfinite(mass_kg) or not 0.0 <= mass_kg <= max_kg:
        raise ValueError(f"payload mass must lie in [0, {max_kg:g}] kg, got {mass_kg}")
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY)
    if body < 0:
        if mass_kg > 0:
            raise ValueError(f"model has no body named {PAYLOAD_BODY!r} to carry a payload")
        return
    mass = max(mass_kg, 1e-9)  # MuJoCo keeps a tiny mass so that the body stays valid
    model.body_mass[body] = mass
    model.body_inertia[body] = payload_inertia(mass)
    geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, PAYLOAD_BODY)
    if geom >= 0:  # drawn only when there is a payload to see
        model.geom_rgba[geom, 3] = 1.0 if mass_kg > 0 else 0.0
    mujoco.mj_setConst(model, data)
