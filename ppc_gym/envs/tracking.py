"""PPCTrackingEnv: safe trajectory tracking in which the proposed PPC law is the inner loop."""

from __future__ import annotations

import os
import sys

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ppc_gym.checks import flag, number, vector
from ppc_gym.control import ProposedPPC
from ppc_gym.control.law import DEFAULT_T_U  # the law's t_u when a gain set gives none
from ppc_gym.envs.gains import GAINS, GainSpace, chi_at
from ppc_gym.envs.generic import arm_gains, arm_ranges
from ppc_gym.envs.scene import Clearance
from ppc_gym.planning.trajectory import Reference
from ppc_gym.plant import Plant
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.results import RunningFigures
from ppc_gym.rollout import EVENTS, ClosedLoop, EventRule
from ppc_gym.tasks import Task, load_task

OBS_CLIP = 10.0  # observations are clipped to +-OBS_CLIP so that the space is bounded
MIN_SPEED_SCALE = 0.1  # rad/s: floor of the default speed scale (a joint the reference keeps still)
# Causes of unsafe physics steps, each counted in info["cost_<part>"]; info["cost"] is their sum
# ("unstable", a non-finite state, is added to the cost when it happens).
COST_PARTS = EVENTS  # ("bound", "domain", "contact", "halt")


_COST_KEYS = tuple((p, f"cost_{p}") for p in COST_PARTS)  # named once, not at every decision


def cost_info(counts: dict[str, int], info: dict | None = None) -> dict[str, float]:
    """info's cost entries for a decision (the total and one entry per cause), into `info` if given."""
    info = {} if info is None else info
    info["cost"] = float(sum(counts.values()))
    for part, key in _COST_KEYS:
        info[key] = float(counts.get(part, 0))
    return info


# The keys of a step's info in their order: each info is a copy of this, filled in (in an episode, where
# the physics leaves code and data cold, the info built as one dict display cost ~8 us a step, this ~3)
_INFO_KEYS = dict.fromkeys(
    ("t", "gains", "action_clipped", "projected", "terminated_by", "cost", *(key for _, key in _COST_KEYS))
    + ("rmste", "max_error_ratio", "min_clearance_m", "saturation_fraction", "saturated", "payload_kg")
)


class PPCTrackingEnv(gym.Env):
    """Track a joint reference with the proposed PPC law; the agent sets the law's gains.

    The law (docs/method.md, "The proposed law") runs at every control step (`plant.dt`: one physics step unless
    `PlantOptions(control_period_s=...)` sets physics substeps); every `decision_interval` control
    steps the agent chooses a_j, c_j and w2_j for every joint. w1_j is the safety bound from the geometry
    and is not an action. With `decision="episode"` an episode is a single step: one gain set
    for the whole run (black-box tuners such as Optuna).

    ## Action space

    `Box(-1, 1, (3n,), float32)`, mapped on log scales to the ranges `a_range`, `c_range`,
    `w2_range` (a (low, high) pair or one per joint): x = -1 is low, x = 1 is high. The ranges below
    are those of tasks with a gain set (Baxter's); on any other arm the ranges are as wide but centred on
    gains fitted to the arm (`ppc_gym.envs.generic.arm_gains`, docs/arms.md), which the zero action sets.

    | index | gain | default range | meaning |
    |---|---|---|---|
    | 0 .. n-1 | a_j | 1 .. 100 | gain of the virtual control theta = -a chi |
    | n .. 2n-1 | c_j | 1 .. 300 | torque gain, tau = -c beta delta |
    | 2n .. 3n-1 | w2_j | 0.5 .. 20 rad/s | bound of lambda2 = alpha dq + a chi |

    Action policy: finite values outside [-1, 1] are clipped (`info["action_clipped"]`); NaN or
    inf is a `ValueError` naming the entries, raised before anything changes. Gains that would
    put |lambda2_j| past `domain_margin` * w2_j at once (raising a_j or lowering w2_j can) are
    projected to the nearest admissible action (`info["projected"]`, per joint).

    ## Observation space

    `Box(-10, 10, (7n + 2,), float32)`, every entry clipped to +-10; it reads the true state.

    | index | observation | scale |
    |---|---|---|
    | 0 .. n-1 | e_j = q_j - q_dj | / w1_j |
    | n .. 2n-1 | lambda2_j with the current gains | / w2_j |
    | 2n .. 3n-1 | dq_j | / speed limit v_j |
    | 3n .. 4n-1 | dq_dj | / v_j |
    | 4n .. 5n-1 | a_j | action coordinate in [-1, 1] |
    | 5n .. 6n-1 | c_j | action coordinate |
    | 6n .. 7n-1 | w2_j | action coordinate |
    | 7n | phase t / T of the reference | 0 .. 1 |
    | 7n + 1 | alpha(t) | 0 .. 1 |

    ## Reward

    Per physics step k the cost rate is mean_j (e_j/w1_j)^2 + `effort_weight` mean_j
    (tau_j/tau_max_j)^2; a step's reward is minus the sum of the rates over its physics steps
    divided by `decision_interval`, so the return is the same with either decision mode. A
    termination subtracts `violation_penalty` (default 100).

    ## Termination, truncation, cost

    Terminated when, for t >= t_u, some |e_j| >= w1_j (the bound is broken; `terminate_on_bound`,
    default True); when the arm touches the scene (`Plant.contact`); on a safety halt (the law's, or
    |e_j| > `halt_limit` when given); when the law leaves its domain (`terminate_on_domain_violation`,
    default True); or if the simulation stops being finite. Truncated at the end of the reference.
    `info["terminated_by"]` names the cause.

    The safety cost counts unsafe *physics* steps, whether or not they end the episode:
    `info["cost"]` is the number of physics steps of this decision that broke a bound (after t_u),
    left the law's domain (a step outside the domain with every bound held), touched the scene or
    halted; `info["cost_bound"]`, `["cost_domain"]`, `["cost_contact"]`, `["cost_halt"]` are the
    parts. On the last step of an episode `info["episode_cost"]` and `info["episode_cost_parts"]`
    hold the episode's totals. This is the signal a constrained (Lagrangian) RL method budgets.

    ## Info

    `t`, `gains` (physical a, c, w2), `action_clipped`, `projected`, `cost`, `rmste` (per joint,
    so far), `max_error_ratio` (max |e_j|/w1_j for t >= t_u, so far), `min_clearance_m` (arm to
    scene, FCL distance at each decision, as in results.json; None without obstacles),
    `saturation_fraction` (so
    far), `saturated` (any joint this step), `payload_kg`, `terminated_by`.

    ## Arguments

    `task` (env id, case name or Task) or, for any arm, `model_xml`, `joints`, `reference`, `w1`
    (see `ppc_gym.envs.generic`), `passive_joints` (True keeps unactuated joints that move the arm, simulated,
    with the clearance from MuJoCo's distances of the whole simulated state); `gravity_compensation`, `plant_options` (also the physics `timestep_s`
    and the law's `control_period_s`); `decision_interval` (control steps, default 50), `decision` ("step" or "episode"); `a_range`, `c_range`,
    `w2_range`; `t_u`; `initial_gains`; `payload_kg`, `payload_range` (drawn uniformly per episode
    from the env's RNG) or `payload_choices` (one of these kg per episode, each as likely: a tuner's
    training payloads and nothing between them); `reset(options={"payload": kg})` overrides; `duration_s` (cut the reference);
    `speed_limit`; reward and termination settings above; `record_trace` (keep the full trace,
    `trace()`); `render_mode` ("rgb_array", or "human" where there is a display: only there is it listed in
    `metadata["render_modes"]`), `width`, `height`.

    ## Episode length

    An episode ends by itself at the end of the reference (`truncated=True`) after `max_episode_steps`
    decisions (the reference's N - 1 control periods / `decision_interval`, rounded up; 1 with
    `decision="episode"`): the last decision ends at the reference's last sample t_{N-1}, which it
    measures and judges (its final observation is of that state), and nothing past it is simulated,
    so no TimeLimit is registered (its length would depend on these kwargs);
    `gym.make(id, max_episode_steps=N)` adds Gymnasium's TimeLimit for a shorter horizon.

    As Gymnasium's MuJoCo envs: `env.unwrapped.model` / `.data` (the plant's MjModel / MjData),
    `.dt` (simulated seconds per env step) and `.frame_skip` (physics steps per env step).

    Parameters
    ----------
    task : str, Task or None
        An env id of envs/ (BaxterShelfPPC-v0, ...), a case name (case1, case2, case3, pick, pick_fast), a task
        YAML file or a `Task` (`tasks.load_task`); `gym.make(ID)` of a task's id passes `task=ID`. None goes
        with `model_xml` (PPCTracking-v0, the generic env); both, or neither, is a ValueError.
    model_xml : str or Path, optional
        The generic env's arm: an MJCF file that exists and loads, hinge joints driven by torque actuators
        (docs/arms.md); coupled or unactuated joints are a ValueError naming them. Only without `task`.
    joints : str or list of str, optional
        With `model_xml`: the joints to control, by name (one string is one joint); None: every actuated
        hinge, in actuator order. A ValueError with a task (which names its own).
    reference : dict or Reference, optional
        With `model_xml`, needed: {"t": s, "q_d": rad (N, n)} (or a `Reference`), t from 0, strictly
        increasing, at most 600 s, q_d inside the limited joints' ranges; or {"start": rad, "goal": rad} (n each) to
        plan in the model's scene, with "duration_s" (s, default "auto") and task-file keys such as
        "planner". Not both forms. A ValueError with a task.
    w1 : float, list of float, "search" or None
        With `model_xml`: the error bounds, rad, one for all joints or one per joint, each >= 1e-6 and at
        most a limited joint's range; needed with arrays; None or "search" with start/goal: searched from the
        scene. A ValueError with a task (whose file gives them).
    passive_joints : bool
        True keeps joints without an actuator that move the controlled links, simulated (False, the
        default: such a model is a ValueError), and takes the clearance from MuJoCo's distances of the
        whole simulated state.
    gravity_compensation : bool
        The robot compensates its links' gravity (not the payload's); default True. It replaces
        `plant_options.gravity_compensation`, whatever that says.
    plant_options : PlantOptions, optional
        The plant's fidelity (`ppc_gym.plant.sim.PlantOptions`): command delay, encoder noise, model
        mismatch, the physics `timestep_s`, the law's `control_period_s`. Default None: the ideal plant,
        the model's timestep, one physics step per control period. Any other type is a ValueError.
    decision_interval : int
        Control periods per env step, a whole number >= 1; default 50. Checked but not used with
        `decision="episode"`.
    decision : str
        "step" (default): a gain set every `decision_interval` control periods; "episode": one env step,
        one gain set for the whole run.
    a_range, c_range, w2_range : (float, float) or array of shape (n, 2), optional
        The action's range of a (rad/s), c and w2 (rad/s): one (low, high) pair or one per joint, finite,
        0 < low < high. Default: 1..100, 1..300, 0.5..20 on a task with a gain set (Baxter's); else as
        wide (log scale), centred on the gains fitted to the arm.
    t_u : float, optional
        s: the time at which alpha(t) reaches 1 and from which the bounds are judged; inside (0, the end
        of the reference, after `duration_s`). Default: the task's gain set's t_u, else 0.1 s.
    initial_gains : dict, optional
        The gains in effect before the first action (each reset): "a", "c" and "w2", each a positive
        number or one per joint, clipped into the action ranges (other keys are not read). Default: the
        task's gain set, or on any other arm the fitted gains (those of the zero action).
    payload_kg : float, optional
        kg at the hand in every episode, in [0, the task's max_payload_kg] (a generic arm: 0 without a
        payload body, else no limit); a pick task grasps it mid-run. Default: the task's.
    payload_range : (float, float), optional
        (low, high) kg, 0 <= low <= high <= max_payload_kg: each reset draws the payload uniformly from
        the env's RNG.
    payload_choices : list of float, optional
        kg, a non-empty list (or array), each in [0, max_payload_kg]: each reset draws one, each as likely.
        At most one of `payload_kg`, `payload_range`, `payload_choices` (else a ValueError);
        `reset(options={"payload": kg})` overrides them for one episode.
    duration_s : float, optional
        s: the reference cut to its samples up to duration_s (at least one control period; a longer one
        keeps it whole). Default: the whole reference.
    speed_limit : float or list of float, optional
        rad/s, > 0, one or one per joint: the scale of dq and dq_d in the observation (default: the task's
        speed limit, else each joint's peak reference speed, at least 0.1 rad/s). With `model_xml` also the
        task's speed limit, which a start/goal reference needs for planning.
    effort_weight : float
        Weight of the effort term of the cost rate (Reward above), in [0, 1e6]; default 0.01.
    violation_penalty : float
        Subtracted from the reward of a step that terminates, in [0, 1e9]; default 100.
    domain_margin : float
        In (0, 1), default 0.9: gains that would put |lambda2_j| past domain_margin * w2_j at once are
        projected (`info["projected"]`).
    terminate_on_domain_violation : bool
        A physics step outside the law's domain ends the episode (default True); False counts it
        (`cost_domain`) and runs on.
    terminate_on_bound : bool
        A broken bound (t >= t_u, |e_j| >= w1_j) ends the episode (default True); False counts it
        (`cost_bound`) and runs on.
    halt_limit : float or list of float, optional
        rad, > 0, one or one per joint: |e_j| past it is a safety halt, which ends the episode
        (`cost_halt`). Default None: the law's own halt alone.
    record_trace : bool
        Keep the episode's full trace for `trace()` (the ppc_gym.rollout.Trace format); default False.
    render_mode : str, optional
        None (default), "rgb_array", or "human" (needs a display; without one a ValueError).
    width, height : int
        Size of the "rgb_array" frames, pixels, whole numbers >= 1; default 640 x 480.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}

    def __init__(
        self,
        task: str | Task | None = None,
        *,
        model_xml=None,
        joints=None,
        reference=None,
        w1=None,
        passive_joints: bool = False,
        gravity_compensation: bool = True,
        plant_options: PlantOptions | None = None,
        decision_interval: int = 50,
        decision: str = "step",
        a_range=None,
        c_range=None,
        w2_range=None,
        t_u: float | None = None,
        initial_gains: dict | None = None,
        payload_kg: float | None = None,
        payload_range=None,
        payload_choices=None,
        duration_s: float | None = None,
        speed_limit=None,
        effort_weight: float = 0.01,
        violation_penalty: float = 100.0,
        domain_margin: float = 0.9,
        terminate_on_domain_violation: bool = True,
        terminate_on_bound: bool = True,
        halt_limit=None,
        record_trace: bool = False,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
    ):
        _check_kwarg_types(
            plant_options,
            gravity_compensation=gravity_compensation,
            record_trace=record_trace,
            terminate_on_domain_violation=terminate_on_domain_violation,
            terminate_on_bound=terminate_on_bound,
            passive_joints=passive_joints,
        )
        self.task = _resolve_task(task, model_xml, joints, reference, w1, speed_limit, passive_joints)
        options = plant_options or PlantOptions()
        if gravity_compensation != options.gravity_compensation:
            options = PlantOptions(**{**options.__dict__, "gravity_compensation": bool(gravity_compensation)})
        self.plant = Plant(self.task.model, joints=self.task.joints, options=options)
        self.reference = _cut(self.task.reference(self.plant.dt), duration_s)
        self.w1 = self.task.checked_w1(self.plant)
        n = self.n = self.plant.n
        self._check_settings(
            decision_interval, decision, domain_margin, effort_weight, violation_penalty, render_mode, width, height
        )
        self.decision_interval, self.decision = int(decision_interval), decision
        # a task with a gain set (Baxter's) keeps it and DEFAULT_RANGES; any other arm gets gains fitted to it
        fitted = None if "ppc" in self.task.gains else arm_gains(self.plant, self.w1, self.reference.q[0])
        given = {"a": a_range, "c": c_range, "w2": w2_range}
        ranges = (
            given if fitted is None else {g: arm_ranges(fitted)[g] if given[g] is None else given[g] for g in GAINS}
        )
        self.gain_space = GainSpace(n, ranges["a"], ranges["c"], ranges["w2"])
        defaults = _task_gains(self.task) if fitted is None else dict(fitted)
        self.t_u = number(  # a t_u past the end judges no step: the run would say "inside bounds" of nothing
            t_u if t_u is not None else defaults.pop("t_u", DEFAULT_T_U),
            "t_u (s, below the run's duration)",
            low=0.0,
            high=float(self.reference.t[-1]),
            low_open=True,
            high_open=True,
        )
        self.initial_gains = self._initial_gains(initial_gains or defaults)
        self.law = ProposedPPC(w1=self.w1, t_u=self.t_u, **self.initial_gains)
        self.loop = ClosedLoop(self.plant, self.law, self.reference, record_lambda=record_trace)
        self.payload_kg, self.payload_range, self.payload_choices = _payload_settings(
            self.task, payload_kg, payload_range, payload_choices
        )
        self.speed_scale = _speed_scale(self.task, self.reference, speed_limit)
        self.effort_weight, self.violation_penalty = float(effort_weight), float(violation_penalty)
        self.domain_margin = float(domain_margin)
        self.terminate_on_domain_violation = bool(terminate_on_domain_violation)
        self.terminate_on_bound = bool(terminate_on_bound)
        self.halt_limit = (
            None
            if halt_limit is None
            else vector(halt_limit, "halt_limit (rad)", n, low=0.0, low_open=True, broadcast=True)
        )
        self.record_trace = bool(record_trace)
        self.clearance = Clearance(self.plant, self.task.scene or self.task.model, live=bool(passive_joints))
        self.action_space = spaces.Box(-1.0, 1.0, (3 * n,), np.float32)
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (7 * n + 2,), np.float32)
        self.render_mode, self._width, self._height, self._renderer = render_mode, int(width), int(height), None
        self.metadata = {  # "human" only where it can open a window (Gymnasium's checker renders each mode listed)
            **self.metadata,
            "render_modes": ["rgb_array", "human"] if _has_display() else ["rgb_array"],
            "render_fps": max(1, round(1.0 / (self.decision_interval * self.plant.dt))),
        }
        self._stats = None
        # fast: per-step accounting compiled and FCL clearance skipped where a bound allows it; False
        # takes the plain numpy path, which gives the same numbers (the tests compare the two)
        self._kernels = _accounting_kernels()
        self.fast = self._kernels is not None
        self._rates = np.empty(self.loop.steps)  # the cost rate of each physics step of a decision
        self._last_step = self.loop.steps - 1  # the reference's last step (the observation's at the end)
        self._t_list = self.reference.t.tolist()  # the info's time, a float without a numpy call
        self._gain_array = None  # the gains in effect, (a, c, w2) flat; the law's are views of it
        self._fast_decision = False  # the last decision took the fast path (its accounting follows it)
        if self.fast:
            self._fast_constants()
        self._events = EventRule(
            t_u=self.t_u,
            stop_on_bound=self.terminate_on_bound,
            stop_on_domain=self.terminate_on_domain_violation,
            halt_limit=self.halt_limit,
        )

    # ----- settings -------------------------------------------------------------------------------
    @staticmethod
    def _check_settings(
        decision_interval, decision, domain_margin, effort_weight, violation_penalty, render_mode, width=640, height=480
    ):
        for name, value in (("decision_interval", decision_interval), ("width", width), ("height", height)):
            if number(value, name, low=1) != int(value):
                raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
        if decision not in ("step", "episode"):
            raise ValueError(f"decision must be 'step' or 'episode', got {decision!r}")
        number(domain_margin, "domain_margin", 0.0, 1.0, low_open=True, high_open=True)
        # upper ends keep every reward finite in float64 (a step's cost rate is O(1) inside the bounds)
        number(effort_weight, "effort_weight", 0.0, 1e6)
        number(violation_penalty, "violation_penalty", 0.0, 1e9)
        if render_mode not in (None, "rgb_array", "human"):
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}")
        if render_mode == "human" and not _has_display():
            # MuJoCo's viewer would end the process (GLFW) on a headless machine
            raise ValueError(
                "render_mode='human' needs a display, and DISPLAY is not set on this machine; "
                "use render_mode='rgb_array' for frames without one"
            )

    def _initial_gains(self, gains: dict) -> dict[str, np.ndarray]:
        """Gains in effect before the first action (shown in the first observation), within range."""
        missing = [g for g in GAINS if g not in gains]
        if missing:
            raise ValueError(f"initial_gains needs {list(GAINS)}, missing {missing}")
        space = self.gain_space
        return {
            g: np.clip(
                vector(gains[g], f"initial_gains[{g!r}]", self.n, low=0.0, low_open=True, broadcast=True),
                space.ranges[g][:, 0],
                space.ranges[g][:, 1],
            )
            for g in GAINS
        }

    # ----- MuJoCo-env conventions (as gymnasium.envs.mujoco.MujocoEnv) ----------------------------
    @property
    def model(self):
        """The plant's mujoco.MjModel."""
        return self.plant.model

    @property
    def data(self):
        """The plant's mujoco.MjData (the live simulation state)."""
        return self.plant.data

    @property
    def frame_skip(self) -> int:
        """Physics steps per env step: decision_interval x the plant's substeps per law update (the
        whole reference with decision="episode"), so that dt = model.opt.timestep x frame_skip."""
        return self._decision_steps * self.plant.substeps

    @property
    def dt(self) -> float:
        """Simulated seconds per env step (the decision period): decision_interval x the control period."""
        return self._decision_steps * self.plant.dt

    @property
    def max_episode_steps(self) -> int:
        """Decisions in an episode that runs to the end of the reference (it is truncated there): its
        N - 1 control periods (t_0 to t_{N-1}) / decision_interval, rounded up."""
        return -(-(self.loop.steps - 1) // self._decision_steps)

    @property
    def _decision_steps(self) -> int:
        """Control periods (integrated control steps) per decision: the whole reference's N - 1 with
        decision="episode"."""
        return self.loop.steps - 1 if self.decision == "episode" else self.decision_interval

    def _decision_stop(self, k0: int) -> int:
        """The loop's step after the last one of the decision that starts at step k0: decision_interval
        steps later, or the end of the reference (N) for the decision whose periods reach t_{N-1}. That
        decision also runs the last sample's step, which measures, judges and records t_{N-1} and
        integrates nothing (ClosedLoop's docstring, "The last sample"), so no decision is asked whose
        physics would lie past the end."""
        stop = k0 + self._decision_steps
        return self.loop.steps if stop >= self._last_step else stop

    # ----- gymnasium API --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"reset options must be a dict such as {{'payload': kg}}, got {options!r}")
        options = dict(options or {})
        payload = options.pop("payload", None)
        if options:
            raise ValueError(f"unknown reset option(s) {sorted(options)}; known: ['payload']")
        payload = self._episode_payload(payload)
        start_kg, changes = self.task.payload_schedule(payload, self.plant.dt)  # a pick task: grasp, release
        self.loop.reset(payload_kg=start_kg, seed=int(self.np_random.integers(2**31)), payload_steps=changes)
        self._gain_array = np.concatenate([self.initial_gains[g] for g in GAINS])
        g, n, law = self._gain_array, self.n, self.law  # as law.set_gains, without its checks (done at init)
        law.a, law.c, law.w2 = g[:n], g[n : 2 * n], g[2 * n :]
        self._fast_decision = False
        self._stats = _EpisodeStats(self.n, payload, self.clearance.min_distance())
        if self.fast and self._finish_head is None:  # the loop keeps its records: made once
            self._fast_records()
        return self._observation(), self._info(False, np.zeros(self.n, bool), dict.fromkeys(COST_PARTS, 0), None)

    def step(self, action):
        stepped = self._step_fused(action) if self.fast else None
        if stepped is not None:
            return stepped
        decision = self._begin_step(action)
        return self._end_step(decision, *self._run(decision[2]))

    # A step in three parts, so that a vector env (ppc_gym.envs.vector) runs the physics of many
    # envs' decisions together: the action's gains, the physics steps (_run), the accounting.
    def _begin_step(self, action) -> tuple[bool, np.ndarray, int, int]:
        """Check and apply the action; returns (clipped, projected, physics steps to run, first step)."""
        s, loop = self._stats, self.loop
        if s is None:
            raise RuntimeError("call reset() before step()")
        if loop.k >= loop.steps or s.over:
            raise RuntimeError("the episode is over: call reset()")
        decided = self._decide_fast(action) if self.fast else None
        self._fast_decision = decided is not None
        if decided is None:  # the plain path, and any action the fast one does not take (it raises here)
            x, clipped = self._validated(action)
            x, projected = self._admissible(x)
            self._gain_array = np.concatenate(list(self.gain_space.to_gains(x).values()))
        else:
            clipped, projected = decided
        # as law.set_gains(**gains) without its checks (16 us a decision): the gains are finite, positive
        # float arrays of n entries by construction, which set_gains would keep as they are
        g, n, law = self._gain_array, self.n, self.law
        law.a, law.c, law.w2 = g[:n], g[n : 2 * n], g[2 * n :]
        k0 = loop.k
        return clipped, projected, self._decision_stop(k0) - k0, k0

    def _end_step(self, decision: tuple, cause: str | None, counts: dict[str, int]):
        """The step's (obs, reward, terminated, truncated, info) after its physics steps ran."""
        clipped, projected, _, k0 = decision
        fast = self.fast and self._fast_decision
        if fast:
            reward, obs, finite = self._finish_fast(k0, cause)
        else:
            reward = self._account(k0, cause)
            obs = self._observation()
            finite = bool(np.isfinite(obs).all())
        return self._conclude(clipped, projected, reward, obs, finite, cause, counts, fast)

    def _conclude(self, clipped, projected, reward: float, obs, finite: bool, cause, counts: dict, fast: bool):
        """The step's (obs, reward, terminated, truncated, info) from its accounting (fast: by the
        compiled calls, which filled self._figures)."""
        if cause is None and not finite:
            cause, counts["unstable"] = "unstable", 1
            reward -= self.violation_penalty
        s = self._stats
        terminated = cause is not None
        truncated = not terminated and self.loop.k >= self.loop.steps
        s.over = terminated or truncated
        s.add_cost(counts)
        info = self._info(clipped, projected, counts, cause, self._figures if fast else None)
        if s.over:  # episode totals, as safe-RL loggers read them
            info["episode_cost"] = s.cost_total
            info["episode_cost_parts"] = dict(s.cost_parts)
        return (obs if finite else np.nan_to_num(obs, nan=0.0)), reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; make the env with render_mode='rgb_array'")
            return None
        if self._renderer is None:
            from ppc_gym.envs.scene import make_renderer

            self._renderer = make_renderer(self.plant.model, self.plant.data, self.plant, self._width, self._height)
        return self._renderer.render(self.render_mode)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ----- the closed loop ------------------------------------------------------------------------
    def _validated(self, action) -> tuple[np.ndarray, bool]:
        raw = np.asarray(action) if isinstance(action, (np.ndarray, list, tuple)) else None
        if raw is None or raw.dtype.kind not in "iuf":  # strings, complex, bool, objects: never converted
            kind = type(action).__name__ if raw is None else f"{type(action).__name__} of dtype {raw.dtype}"
            raise ValueError(
                f"action must be a real array of shape ({3 * self.n},) (a, c, w2 per joint), "
                f"got a {kind}: {np.array2string(np.asarray(action, dtype=object), threshold=12)}"
            )
        x = raw.astype(float)
        if x.shape != (3 * self.n,):
            raise ValueError(f"action must have shape ({3 * self.n},) (a, c, w2 per joint), got {x.shape}")
        if not np.isfinite(x).all():
            bad = np.flatnonzero(~np.isfinite(x))
            raise ValueError(
                f"action entries {bad.tolist()} are not finite ({x[bad].tolist()}); "
                "actions must be finite numbers (values outside [-1, 1] are clipped)"
            )
        clipped = bool((np.abs(x) > 1.0).any())
        return np.clip(x, -1.0, 1.0), clipped

    def _admissible(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project the action so that the new gains keep |lambda2| within the margin at once."""
        if self.fast:
            _, alpha_dq, chi, _ = self._transformed()
            return self.gain_space.project(x, alpha_dq, chi, self.domain_margin)
        k = self._ref_step
        q, dq = self._state()
        al = self.law.alpha(float(self.reference.t[k]))
        chi = chi_at(al * (q - self.reference.q[k]), self.w1)
        return self.gain_space.project(x, al * dq, chi, self.domain_margin)

    @property
    def _gains(self) -> dict[str, np.ndarray]:
        """The gains in effect by name: views of the one flat array (a, c, w2) the law's gains view too."""
        return dict(zip(GAINS, self._gain_array.reshape(3, self.n)))

    @property
    def _ref_step(self) -> int:
        """The reference's step of the state now (its last step once the episode has run to the end)."""
        return min(self.loop.k, self._last_step)

    def _fast_constants(self) -> None:
        """What the fast path passes to its compiled calls, made once (the plant's data, the reference
        and the scratch are the same objects for the env's life; a numba call pays ~0.1 us for each
        argument, more for each looked up and packed at every decision): the gain space's (3, n)
        columns flat, the state's addresses, the fast path's gains and logs, scratch arrays."""
        n, p, ref = self.n, self.plant, self.reference
        low, high, log_low, log_span = (np.ascontiguousarray(c).reshape(-1) for c in self.gain_space._stacked)
        self._adr = p.qpos_adr.astype(np.int64), p.dof_adr.astype(np.int64)
        x, exponent, held = np.empty(3 * n), np.empty(3 * n), np.empty(3 * n)
        alpha_dq, chi = np.empty(n), np.empty(n)
        # the gains of a fast decision and the log of those held in range (GainSpace.to_action's)
        self._fast_gains, self._fast_logs = np.empty(3 * n), np.empty(3 * n)
        self._fast_views = self._fast_gains[:n], self._fast_gains[n : 2 * n], self._fast_gains[2 * n :]  # a, c, w2
        self._figures = np.empty((2, n))  # RMSTE and saturated fraction of the episode so far
        self._fast_scratch = x, alpha_dq, chi, held
        self._fast_ranges = low, high, log_low, log_span
        self._fast_dtypes = (np.dtype(np.float64), np.dtype(np.float32))
        self._action_shape, self._obs_size = (3 * n,), 7 * n + 2
        data = p.data
        self._decide_args = (data.qpos, data.qvel, *self._adr, ref.q, ref.t, self.t_u, self.w1, log_low, log_span)
        self._decide_args += (x, exponent, alpha_dq, chi)
        self._exponent = exponent
        self._admit_args = (alpha_dq, chi, low, high, held)
        self._finish_tail = (ref.q, ref.dq, ref.t, self.w1, p.effort_limit, self.t_u, self._rates, data.qvel)
        self._finish_tail += (self._adr[1], self._fast_gains, self._fast_logs, log_low, log_span, self.speed_scale)
        self._finish_tail += (max(ref.duration, 1e-12), OBS_CLIP, self._figures)
        self._finish_head = None  # made at the first reset, with the loop's records (kept over its life)
        self._dstate = None  # _decision_state, made at the first fused step

    def _decision_state(self, skip_args: tuple):
        """What `_accounting.decision` reads that stays the same over the env's life, as one numba StructRef (one argument to unbox instead of ~70):
        run_ppc's constants and records, the law's gains (the fast path's views), finish's constants and
        the clearance's skip-test arrays."""
        fixed, records, judging = self.loop.compiled_constants(self._events)
        p, law, (a, c, w2), (_, alpha_dq, chi, _) = self.plant, self.law, self._fast_views, self._fast_scratch
        plant = (law.w1, w2, a, c, law.t_u, p.effort_limit, p.torque_per_ctrl, p.substeps, p.options.command_delay)
        plant += (p.saturated,)
        self._state_counts = np.zeros(4, dtype=np.int64)
        return self._kernels.decision_state(
            fixed,
            plant,
            records,
            judging,
            self._state_counts,
            self._fast_gains,
            alpha_dq,
            chi,
            self._last_step,
            self._finish_tail,
            skip_args,
        )

    def _fast_records(self) -> None:
        """The fast path's arguments that hold the loop's records (allocated at its first reset)."""
        loop = self.loop
        self._finish_head = (
            self.plant.data.qpos,
            self._adr[0],
            *(loop.records(key) for key in ("q", "tau", "saturated")),
        )

    def _decide_fast(self, action):
        """_validated, _admissible and to_gains in two compiled calls and numpy's exp and log (the same
        numbers): (clipped, projected), the gains in self._gain_array; or None for an action it does not
        take (not real, not of shape (3n,), or not finite: the plain path then raises the error). A list,
        tuple or integer array is made float64 first, as the plain checks make it."""
        code = self._decide_code(action)
        if code is None:
            return None
        kernels = self._kernels
        gains, (x, alpha_dq, chi, held) = self._fast_gains, self._fast_scratch
        np.exp(self._exponent, out=gains)
        projected = np.empty(self.n, dtype=bool)
        if kernels.inadmissible(gains, projected, self.domain_margin, *self._admit_args):
            low, high, log_low, log_span = self._fast_ranges
            x, projected = self.gain_space.project(x, alpha_dq, chi, self.domain_margin)
            np.exp(log_low + 0.5 * (x + 1.0) * log_span, out=gains)  # to_gains, flat
            np.clip(gains, low, high, out=held)
        np.log(held, out=self._fast_logs)
        self._gain_array = gains
        return code == 1, projected

    def _decide_code(self, action) -> int | None:
        """The `decide` kernel on the action (x, each gain's exponent, alpha dq and chi into the fast
        path's scratch): 1 if some entry was clipped, else 0; None for an action the fast path does not
        take (not real, not of shape (3n,), or not finite). A list, tuple or integer array is made
        float64 first, as the plain checks make it."""
        if type(action) is not np.ndarray:
            if type(action) is not list and type(action) is not tuple:
                return None
            action = np.asarray(action)  # as _validated
        if action.dtype not in self._fast_dtypes:
            if action.dtype.kind not in "iu":  # bool, complex, float16, strings, objects: the plain checks
                return None
            action = action.astype(np.float64)
        if action.shape != self._action_shape:
            return None
        code = self._kernels.decide(action, self._ref_step, *self._decide_args)
        return None if code < 0 else code

    def _step_fused(self, action):
        """step() as the `decide` kernel, numpy's exp, clip and log, and one compiled call for the rest
        (`_accounting.decision`: the projection's test, the physics steps, the accounting, the observation
        and the clearance's skip test): the numbers of _begin_step, _run and _end_step, which a vector
        env runs apart. None, with nothing changed, where it does not apply (an action the fast checks do
        not take, a loop that is not compiled, the clearance's first query or no compiled skip test):
        step() then takes the three parts, which also raise the errors."""
        s, loop = self._stats, self.loop
        if s is None or loop.k >= loop.steps or s.over or not loop.compiled:
            return None
        if loop.payload_steps and loop.changes_payload_before(self._decision_stop(loop.k)):
            return None  # the payload changes within the decision: the three parts run it in segments
        skip = self.clearance.compiled_skip(s.min_clearance)
        code = None if skip is None else self._decide_code(action)
        if code is None:
            return None
        gains, (x, alpha_dq, chi, held), logs = self._fast_gains, self._fast_scratch, self._fast_logs
        low, high, log_low, log_span = self._fast_ranges
        np.exp(self._exponent, out=gains)
        # GainSpace.to_action's clip (np.clip is minimum(maximum(.)): its values, without its Python
        # wrapper's microsecond) and log, for the observation
        np.minimum(np.maximum(gains, low, out=held), high, out=held)
        np.log(held, out=logs)
        self._gain_array, self._fast_decision, n, law = gains, True, self.n, self.law
        law.a, law.c, law.w2 = self._fast_views  # as _begin_step
        k0 = loop.k
        stop = self._decision_stop(k0)
        if self._dstate is None:  # the loop's records and the rule's constants stay over its life
            self._dstate = self._decision_state(skip[0])
        q_noise, dq_noise, noisy = loop.compiled_noise(stop)
        projected = np.empty(n, dtype=bool)
        obs = np.empty(self._obs_size, dtype=np.float32)
        stats = (s.sum_sq, s.max_ratio, s.saturated_steps)
        args = (k0, stop, self.plant._tau_prev, q_noise, dq_noise, stats, s.count, self.effort_weight, obs, *skip[1:])
        kernels, margin, state = self._kernels, self.domain_margin, self._dstate
        out = kernels.decision(state, True, margin, projected, *args)
        if out[2]:  # the gains need the projection (no step ran): as _decide_fast, then the rest
            x, projected = self.gain_space.project(x, alpha_dq, chi, margin)
            np.exp(log_low + 0.5 * (x + 1.0) * log_span, out=gains)  # to_gains, flat
            np.clip(gains, low, high, out=held)
            np.log(held, out=logs)
            out = kernels.decision(state, False, margin, projected, *args)
        k, run_code, _, total, saturated, finite, doubt = out
        cause, counts = loop.compiled_chunk_done(k0, k, run_code, self._state_counts, noisy)
        s.count += k - k0
        if doubt:
            s.min_clearance = self.clearance.asked_min(s.min_clearance, skip[0][-2], posed=True)
        s.saturated_last = bool(saturated)
        reward = -float(total) / self.decision_interval
        if cause is not None:
            reward -= self.violation_penalty
        return self._conclude(code == 1, projected, reward, obs, bool(finite), cause, counts, True)

    def _finish_fast(self, k0: int, cause: str | None) -> tuple[float, np.ndarray, bool]:
        """_account and _observation in one compiled call (the same numbers), with the clearance's
        skip test where it runs: (reward, obs, finite); fills self._figures for _info."""
        s, clearance = self._stats, self.clearance
        k1 = self.loop.k
        s.count += k1 - k0
        obs = np.empty(self._obs_size, dtype=np.float32)
        args = (*self._finish_head, k0, k1, min(k1, self._last_step), s.sum_sq, s.max_ratio, s.saturated_steps)
        args += (s.count, self.effort_weight, obs, *self._finish_tail)
        skip = clearance.compiled_skip(s.min_clearance)
        if skip is None:
            total, saturated, finite = self._kernels.finish(*args)
            s.min_clearance = clearance.running_min(s.min_clearance)
        else:  # the clearance's skip test in the same call; FCL only where it leaves a link in doubt
            total, saturated, finite, doubt = self._kernels.finish_and_skip(*skip, *args)
            if doubt:
                s.min_clearance = clearance.asked_min(s.min_clearance, skip[0][-2], posed=True)
        s.saturated_last = bool(saturated)
        reward = -float(total) / self.decision_interval
        if cause is not None:
            reward -= self.violation_penalty
        return reward, obs, bool(finite)

    def _run(self, steps: int) -> tuple[str | None, dict[str, int]]:
        """Physics steps until the decision ends or a termination cause; returns the cause and the
        number of unsafe physics steps per cause (COST_PARTS), counted whether or not they terminate
        (the compiled loop judges every step; see ppc_gym.rollout.EventRule)."""
        return self.loop.run_chunk(steps, self._events)

    def _account(self, k0: int, cause: str | None) -> float:
        """Reward of the physics steps k0..k, and the running episode figures: compiled when `fast`,
        else `_account_numpy`, the plain statement (the same numbers; tests/test_env_speed.py)."""
        if not self.fast:
            return self._account_numpy(k0, cause)
        k1, s, loop = self.loop.k, self._stats, self.loop
        total, saturated = self._kernels.account(
            loop.records("q"),
            loop.records("tau"),
            loop.records("saturated"),
            self.reference.q,
            self.reference.t,
            k0,
            k1,
            self.w1,
            self.plant.effort_limit,
            self.effort_weight,
            self.t_u,
            s.sum_sq,
            s.max_ratio,
            s.saturated_steps,
            self._rates,
        )
        s.count += k1 - k0
        s.saturated_last = bool(saturated)
        s.min_clearance = self.clearance.running_min(s.min_clearance)
        reward = -float(total) / self.decision_interval
        if cause is not None:
            reward -= self.violation_penalty
        return reward

    def _account_numpy(self, k0: int, cause: str | None) -> float:
        k1 = self.loop.k
        rec = self.loop.arrays(k0, k1, keys=("q", "tau", "saturated"))
        ratio = (rec["q"] - self.reference.q[k0:k1]) / self.w1
        judged = self.reference.t[k0:k1] >= self.t_u
        effort = rec["tau"] / self.plant.effort_limit
        rate = np.mean(ratio * ratio, axis=1) + self.effort_weight * np.mean(effort * effort, axis=1)
        reward = -float(rate.sum()) / self.decision_interval
        self._stats.add(ratio * self.w1, ratio[judged], rec["saturated"], self.clearance.min_distance())
        if cause is not None:
            reward -= self.violation_penalty
        return reward

    # ----- observation and info ---------------------------------------------------------------------
    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        """The true joint state (not the encoders: the observation must not draw the plant's noise)."""
        p = self.plant
        return p.data.qpos[p.qpos_adr].copy(), p.data.qvel[p.dof_adr].copy()

    def _transformed(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """(alpha, alpha dq, chi, lambda2) of the true state now, by the law's compiled functions."""
        k = self._ref_step
        q, dq = self._state()
        alpha_dq, chi, lambda2 = np.empty(self.n), np.empty(self.n), np.empty(self.n)
        al = self._kernels.transformed(
            q,
            dq,
            self.reference.q[k],
            self.w1,
            self.law.a,
            float(self.reference.t[k]),
            self.t_u,
            alpha_dq,
            chi,
            lambda2,
        )
        return al, alpha_dq, chi, lambda2

    def _observation(self) -> np.ndarray:
        """The observation (the table above): compiled when `fast`, else `_observation_numpy`."""
        if not self.fast:
            return self._observation_numpy()
        k = self._ref_step
        t = float(self.reference.t[k])
        al, _, _, lambda2 = self._transformed()
        p = self.plant
        obs = np.empty(7 * self.n + 2, dtype=np.float32)
        self._kernels.observation(
            p.data.qpos[p.qpos_adr],
            p.data.qvel[p.dof_adr],
            self.reference.q[k],
            self.reference.dq[k],
            self.w1,
            self.law.w2,
            lambda2,
            self.speed_scale,
            self.gain_space.to_action(self._gains),
            t / max(self.reference.duration, 1e-12),
            al,
            OBS_CLIP,
            obs,
        )
        return obs

    def _observation_numpy(self) -> np.ndarray:
        k = self._ref_step
        t = float(self.reference.t[k])
        q, dq = self._state()
        lambda1, lambda2 = self.law.transformed_errors(t, q, dq, self.reference.q[k])
        gain_coords = self.gain_space.to_action(self._gains)
        obs = np.concatenate(
            [
                (q - self.reference.q[k]) / self.w1,
                lambda2 / self.law.w2,
                dq / self.speed_scale,
                self.reference.dq[k] / self.speed_scale,
                gain_coords,
                [t / max(self.reference.duration, 1e-12), self.law.alpha(t)],
            ]
        )
        return np.clip(obs, -OBS_CLIP, OBS_CLIP).astype(np.float32)

    def _info(
        self,
        clipped: bool,
        projected: np.ndarray,
        counts: dict[str, int],
        cause: str | None,
        figures: np.ndarray | None = None,
    ) -> dict:
        """The step's info; figures: (RMSTE, saturated fraction) as _finish_fast computed them, else
        computed here."""
        s = self._stats
        rmste, saturation = (s.rmste(), s.saturation_fraction()) if figures is None else figures.tolist()
        gains, n = self._gain_array.tolist(), self.n
        info = _INFO_KEYS.copy()
        info["t"] = self._t_list[self._ref_step]
        info["gains"] = {"a": gains[:n], "c": gains[n : 2 * n], "w2": gains[2 * n :]}  # GAINS' order
        info["action_clipped"], info["projected"], info["terminated_by"] = clipped, projected, cause
        cost_info(counts, info)
        info["rmste"], info["max_error_ratio"], info["min_clearance_m"] = rmste, s.max_ratio.tolist(), s.min_clearance
        info["saturation_fraction"], info["saturated"], info["payload_kg"] = saturation, s.saturated_last, s.payload_kg
        return info

    # ----- helpers for users ----------------------------------------------------------------------------
    def gains_to_action(self, a, c, w2) -> np.ndarray:
        """The action that sets these gains (clipped into the ranges). float64, so that the gains
        come back to within roundoff (a float32 action moves them by ~1e-7 relative). Each gain is
        a positive finite number or one per joint (inf or -5 is refused, not clipped to an end)."""
        gains = {"a": a, "c": c, "w2": w2}
        return self.gain_space.to_action(
            {g: vector(v, f"gain {g}", self.n, low=0.0, low_open=True, broadcast=True) for g, v in gains.items()}
        )

    def trace(self):
        """The episode's full trace (needs record_trace=True): the format of ppc_gym.rollout.Trace."""
        if not self.record_trace:
            raise RuntimeError("make the env with record_trace=True to keep the trace")
        return self.loop.trace()

    def _episode_payload(self, payload) -> float:
        if payload is None:
            if self.payload_choices is not None:
                return self.payload_choices[int(self.np_random.integers(len(self.payload_choices)))]
            if self.payload_range is None:
                return self.payload_kg
            low, high = self.payload_range
            return float(self.np_random.uniform(low, high))
        return self.task.payload(payload, "reset option 'payload'")


class _EpisodeStats(RunningFigures):
    """Running figures of an episode for info (RMSTE, max |e|/w1, saturation, clearance: those of
    results.metrics, added decision by decision) and its safety cost."""

    def __init__(self, n: int, payload_kg: float, clearance: float | None):
        super().__init__(n, clearance)
        self.payload_kg = payload_kg
        self.over = False
        self.cost_parts = dict.fromkeys(COST_PARTS, 0)

    def add_cost(self, counts: dict[str, int]) -> None:
        for part, count in counts.items():
            self.cost_parts[part] = self.cost_parts.get(part, 0) + count

    @property
    def cost_total(self) -> float:
        return float(sum(self.cost_parts.values()))


def _accounting_kernels():
    """ppc_gym.envs._accounting (numba), or None where numba is missing."""
    try:
        from ppc_gym.envs import _accounting
    except ImportError:
        return None
    return _accounting


def _resolve_task(task, model_xml, joints, reference, w1, speed_limit, passive_joints=False) -> Task:
    if model_xml is not None:
        if task is not None:
            raise ValueError("give either task (an env id or Task) or model_xml for a generic arm, not both")
        from ppc_gym.envs.generic import generic_task

        return generic_task(
            model_xml, reference, joints=joints, w1=w1, speed_limit=speed_limit, passive_joints=passive_joints
        )
    if task is None:
        raise ValueError("PPCTracking-v0 needs model_xml=PATH and reference=..., or task=ENV_ID")
    if any(v is not None for v in (joints, reference, w1)):
        raise ValueError("joints, reference and w1 go with model_xml; a task defines its own")
    return task if isinstance(task, Task) else load_task(task)


def _task_gains(task: Task) -> dict:
    """The PPC gains (a, c, w2, t_u) of the task's gain set."""
    from ppc_gym.control.gain_sets import load_gain_set

    values = load_gain_set(task.gains["ppc"]).values
    return {k: values[k] for k in ("a", "c", "w2", "t_u") if k in values}


def _cut(reference: Reference, duration_s: float | None) -> Reference:
    if duration_s is None:
        return reference
    number(duration_s, "duration_s (s, at least one control period)", low=reference.dt)  # a run of no step is none
    keep = reference.t <= duration_s + 0.5 * reference.dt
    return Reference(t=reference.t[keep], q=reference.q[keep], dq=reference.dq[keep])


def _check_kwarg_types(plant_options, **flags) -> None:
    """Switches are booleans (bool("no") is True) and plant_options a PlantOptions."""
    if plant_options is not None and not isinstance(plant_options, PlantOptions):
        raise ValueError(f"plant_options must be a ppc_gym.plant.sim.PlantOptions or None, got {plant_options!r}")
    for name, value in flags.items():
        flag(value, name)


def _has_display() -> bool:
    """False on a Linux machine with no DISPLAY / WAYLAND_DISPLAY, where MuJoCo's viewer cannot open."""
    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _payload_settings(task: Task, payload_kg, payload_range, payload_choices):
    """(payload_kg, payload_range or None, payload_choices or None)"""
    given = [
        name
        for name, v in (
            ("payload_kg", payload_kg),
            ("payload_range", payload_range),
            ("payload_choices", payload_choices),
        )
        if v is not None
    ]
    if len(given) > 1:
        raise ValueError(f"give one of payload_kg, payload_range and payload_choices, got {' and '.join(given)}")
    if payload_choices is not None:
        if isinstance(payload_choices, np.ndarray):
            payload_choices = payload_choices.tolist()  # an array of payloads is a list of them
        if isinstance(payload_choices, (str, bytes)) or not hasattr(payload_choices, "__len__") or not payload_choices:
            raise ValueError(f"payload_choices must be a non-empty list of payloads (kg), got {payload_choices!r}")
        choices = tuple(task.payload(p, "payload_choices") for p in payload_choices)
        return task.payload_kg, None, choices
    if payload_range is not None:
        low, high = vector(payload_range, "payload_range (kg, low and high)", 2, 0.0, task.max_payload_kg)
        if not low <= high:
            raise ValueError(
                f"payload_range must satisfy 0 <= low <= high <= {task.max_payload_kg:g} kg, got {payload_range}"
            )
        return task.payload_kg, (float(low), float(high)), None
    payload = task.payload_kg if payload_kg is None else task.payload(payload_kg)
    return payload, None, None


def _speed_scale(task: Task, reference: Reference, speed_limit) -> np.ndarray:
    """Speed used to scale dq and dq_d: given, the task's limit, or the reference's peak speed."""
    value = speed_limit if speed_limit is not None else task.speed_limit
    if value is None:
        return np.maximum(np.abs(reference.dq).max(axis=0), MIN_SPEED_SCALE)
    return vector(value, "speed_limit (rad/s)", reference.q.shape[1], low=0.0, low_open=True, broadcast=True)
