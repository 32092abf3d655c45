"""Figures of the shelf cases, rendered offscreen (headless: MUJOCO_GL=egl): the arm in the shelf at a few
instants (the paper's Figure 10) and the end-effector path in the shelf (Figure 6c)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from ppc_gym.atomic import save_figure
from ppc_gym.plant.model import load_model
from ppc_gym.plant.render import offscreen_renderer

SIDE_VIEW = {"lookat": (0.42, -0.62, 0.25), "distance": 2.3, "azimuth": 45.0, "elevation": -12.0}
SEE_THROUGH = ("side_left", "side_right")  # the side facing the camera hides the arm: draw it faint


def _scene(scene, see_through=SEE_THROUGH, alpha=0.2):
    model = load_model(scene)
    for name in see_through:
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if g >= 0:
            model.geom_rgba[g, 3] = alpha
    return model, mujoco.MjData(model)


def _camera(view: dict) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.lookat[:] = view["lookat"]
    cam.distance, cam.azimuth, cam.elevation = view["distance"], view["azimuth"], view["elevation"]
    return cam


def _pose(model, data, joints, q):
    for name, v in zip(joints, q):
        data.qpos[model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)]] = v
    mujoco.mj_forward(model, data)


def hand_positions(scene, joints, Q, site: str = "hand") -> np.ndarray:
    """World positions of a site (the hand) along joint configurations Q, shape (N, 3)."""
    model = load_model(scene)
    data = mujoco.MjData(model)
    s = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if s < 0:
        raise ValueError(f"scene has no site named {site!r}")
    out = np.zeros((len(Q), 3))
    for i, q in enumerate(Q):
        _pose(model, data, joints, q)
        out[i] = data.site_xpos[s]
    return out


def _add_path(scene_view: mujoco.MjvScene, points: np.ndarray, rgba, radius=0.006):
    """Draw a polyline into a rendered scene as thin capsules (visual only)."""
    for a, b in zip(points[:-1], points[1:]):
        if scene_view.ngeom >= scene_view.maxgeom:
            break
        g = scene_view.geoms[scene_view.ngeom]
        mujoco.mjv_initGeom(
            g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.zeros(9), np.asarray(rgba, dtype=np.float32)
        )
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, radius, a, b)
        scene_view.ngeom += 1


def render_instants(scene, joints, t, Q, instants, path: str | Path, view: dict | None = None, size=(480, 400)) -> Path:
    """The arm at the given times (s) of a joint trajectory (t, Q), one panel each (Figure 10)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model, data = _scene(scene)
    renderer = offscreen_renderer(model, size[1], size[0])
    cam = _camera(view or SIDE_VIEW)
    cols = min(3, len(instants))
    rows = int(np.ceil(len(instants) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 3.4 * rows * size[1] / size[0]), squeeze=False)
    for ax in axes.flat[len(instants) :]:
        ax.axis("off")
    for ax, ti in zip(axes.flat, instants):
        k = int(np.argmin(np.abs(np.asarray(t) - ti)))
        _pose(model, data, joints, Q[k])
        renderer.update_scene(data, cam)
        ax.imshow(renderer.render())
        ax.set_title(f"t = {t[k]:.2f} s", fontsize=9)
        ax.axis("off")
    renderer.close()
    fig.tight_layout()
    return _save(fig, path)


def render_hand_path(
    scene, joints, Q, path: str | Path, Q_actual=None, view: dict | None = None, size=(720, 600)
) -> Path:
    """The end-effector path of a trajectory drawn in the shelf, the arm at start and goal
    (Figure 6c). Q_actual (a run's q) is drawn too when given."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model, data = _scene(scene)
    renderer = offscreen_renderer(model, size[1], size[0])
    cam = _camera(view or SIDE_VIEW)
    hand = hand_positions(scene, joints, Q[:: max(1, len(Q) // 300)])
    images = []
    for q in (Q[0], Q[-1]):
        _pose(model, data, joints, q)
        renderer.update_scene(data, cam)
        _add_path(renderer.scene, hand, (0.1, 0.45, 0.95, 1.0))
        if Q_actual is not None:
            _add_path(
                renderer.scene,
                hand_positions(scene, joints, Q_actual[:: max(1, len(Q_actual) // 300)]),
                (0.95, 0.5, 0.1, 1.0),
                radius=0.004,
            )
        images.append(renderer.render())
    renderer.close()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4))
    for ax, img, title in zip(axes, images, ("start (middle layer)", "goal (lower layer)")):
        ax.imshow(img)
        ax.set_title(title + ": hand path in blue" + (", run in orange" if Q_actual is not None else ""), fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path) -> Path:
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def shelf_figures(task, out_dir: str | Path, run_q=None, dt: float = 1e-3) -> list[Path]:
    """Both figures for a planned task (its reference; a run's q overlaid when given)."""
    ref = task.reference(dt)
    scene = task.scene or task.model
    T = ref.duration
    instants = np.linspace(0.0, T, 6)
    out = Path(out_dir)
    return [
        render_instants(scene, task.joints, ref.t, ref.q, instants, out / "arm_in_shelf.png"),
        render_hand_path(scene, task.joints, ref.q, out / "hand_path.png", Q_actual=run_q),
    ]
