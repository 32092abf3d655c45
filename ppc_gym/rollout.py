"""The closed loop: a controller tracks a reference on a plant, one physics step at a time."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ppc_gym import compiled as fast
from ppc_gym.control import Controller, ProposedPPC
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
        out = {
            k: getattr(self, k)
            for k in ("t", "q", "qd", "dq", "dqd", "tau", "tau_cmd", "saturated", "domain_violation", "contact")
        }
        out["e"] = self.e
        for k in ("lambda1", "lambda2", "clearance"):
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
        return out


EVENTS = ("bound", "domain", "contact", "halt")  # what can end a chunk of the env (run_chunk)


@dataclass(frozen=True)
class EventRule:
    """How `ClosedLoop.run_chunk` judges each physics step, as PPCTrackingEnv does.

    A step whose law left its domain is a `bound` step when t >= t_u and some |q_j - q_d,j| >= w1_j
    (the law's w1, measured q), else a `domain` step; `contact` is the arm touching the scene and
    `halt` the controller's halt or some |q_j - q_d,j| > halt_limit_j. Every such step is counted;
    bound and domain steps end the chunk only when their stop flag says so, contact and halt always.
    """

    t_u: float
    stop_on_bound: bool = True
    stop_on_domain: bool = True
    halt_limit: np.ndarray | None = None


class ClosedLoop:
    """The closed loop one physics step at a time: measure, control, actuate, record.

    `rollout()` runs it to the end; the Gymnasium env runs it a decision interval at a time and
    changes the gains in between. Every step is recorded into arrays allocated at `reset()`.

    With the proposed PPC law (`ProposedPPC`, the law the env and the tuners run) `run()` and
    `run_chunk()` go through the compiled loop of `ppc_gym.compiled` (bit-identical trace; a step,
    physics included, costs about what bare mj_step does, 3.5-5x less than the Python loop);
    `step()` is always the Python path and the two can be mixed; `compiled=False` forces Python.
    PID and the two-funnel law stay in Python: they are baselines run a few times per table (no
    tuner or env runs them), so a second, compiled copy of each law would cost more than it saves.

    The last sample. A reference of N samples t_0..t_{N-1} runs as N steps (rows): step k measures
    the state at t_k, computes the command and integrates to t_{k+1}, except the last, which
    integrates nothing (Plant.step(advance=False)), so the plant stops at t_{N-1}, the end of the
    reference, and no period past it is simulated. That step is still measured, judged and recorded
    in full, with the values the integrated step used to record: q, dq, the command, lambda and the
    domain flag come from the measurement at t_{N-1}; tau and saturated are the command clipped (and
    delayed) as the plant would apply it, which needs no integration; contact is the contact of the
    state at t_{N-1}, by mj_forward's collision detection, i.e. what mj_step's forward pass found
    there before integrating (with several physics substeps per period the last row no longer looks
    at the substeps past t_{N-1}). So a run's trace is the one the integrated last step gave, row for
    row, and every figure judged from it (worst |e|/w1, RMSTE, domain, bound and contact counts,
    saturation) is unchanged; only the state after the run (the plant's time, qpos, qvel, mjData)
    is that of t_{N-1} rather than t_{N-1} + dt. A record one row shorter would instead leave the
    sample at t_{N-1} unmeasured and unjudged. (The env runs the last sample in the decision whose
    periods reach t_{N-1}, so that sample's command is that decision's: PPCTrackingEnv._decision_stop.)
    """

    KEYS = ("q", "dq", "tau", "tau_cmd", "saturated", "domain_violation", "contact", "lambda1", "lambda2")

    def __init__(
        self,
        plant: Plant,
        controller: Controller,
        reference: Reference,
        record_lambda: bool = True,
        compiled: bool | None = None,
    ):
        if abs(reference.dt - plant.dt) > 1e-12:
            raise ValueError(f"reference step {reference.dt} s differs from the plant's {plant.dt} s")
        if reference.q.shape[1] != plant.n:
            raise ValueError(f"reference has {reference.q.shape[1]} joints, plant controls {plant.n}")
        self.plant, self.controller, self.reference = plant, controller, reference
        self.has_lambda = record_lambda and hasattr(controller, "lambda2")
        can_compile = type(controller) is ProposedPPC and fast.available()
        if compiled and not can_compile:
            raise ValueError(
                f"compiled=True needs the ProposedPPC law and numba; got {type(controller).__name__}"
                f" (compiled loop {'available' if fast.available() else 'unavailable'} here)"
            )
        self.compiled = can_compile if compiled is None else bool(compiled)
        self._views = fast.data_views(plant.data) if self.compiled else None
        self._adr = tuple(a.astype(np.int64) for a in (plant.qpos_adr, plant.dof_adr, plant.actuators))
        self._no_halt_limit = np.zeros(0)
        self._fixed_args = None  # _run_compiled's arguments that never change, made on first use
        self._event_args = None  # (EventRule or None, run_ppc's arguments for it), made once per rule
        self._no_noise = np.zeros((0, plant.n))
        self._qd = np.ascontiguousarray(reference.q, dtype=float)
        self._t_ref = np.ascontiguousarray(reference.t, dtype=float)
        self._dqd, self._t = reference.dq, reference.t.tolist()
        self.k = 0
        self._last = reference.steps - 1  # the last sample: measured and recorded, not integrated
        self.payload_steps, self._next_change = (), 0
        self._alloc()

    @property
    def steps(self) -> int:
        return self.reference.steps

    @property
    def done(self) -> bool:
        """The reference has been run to its end, or the controller halted the robot."""
        return self.k >= self.steps or self.controller.halted

    def _alloc(self) -> None:
        """Records emptied: allocated (zeroed) once, then kept: every step writes its rows before anything
        reads them (rows k.. are stale), so a reset neither allocates nor zeroes 9 arrays of the whole run
        (0.1-0.3 ms a run), and a compiled caller may hold them over runs (the env's decision state)."""
        self._noise, self._noise_pos = None, 0  # encoder noise drawn ahead for the compiled loop
        if getattr(self, "_rec_args", None) is not None:
            return
        N, n = self.steps, self.plant.n
        self._rec = {
            key: np.zeros(
                (N,) if key == "contact" else (N, n),
                dtype=bool if key in ("saturated", "domain_violation", "contact") else float,
            )
            for key in self.KEYS
        }
        self._rec_args = tuple(self._rec[key] for key in self.KEYS)  # KEYS is run_ppc's order of its records

    def reset(self, q0=None, payload_kg: float = 0.0, seed: int | None = None, payload_steps=()) -> None:
        """Arm at rest at q0 (default q_d(0)) carrying payload_kg, controller reset, records emptied.
        `payload_steps`: (control step, mass) changes of the payload during the run (a pick's grasp and
        release, ppc_gym.planning.pick), each applied before its step is measured (Plant.change_payload)."""
        self.payload_steps = _checked_payload_steps(payload_steps)
        self._next_change = 0
        self.plant.reset(self.reference.q[0] if q0 is None else q0, payload_kg=payload_kg, seed=seed)
        self.controller.reset()
        self.k = 0
        self._alloc()

    def _change_payload_due(self) -> None:
        """The payload changes due at step k (and any skipped before it), applied before the step."""
        steps = self.payload_steps
        while self._next_change < len(steps) and steps[self._next_change][0] <= self.k:
            self.plant.change_payload(steps[self._next_change][1])
            self._next_change += 1

    def next_payload_change(self) -> int:
        """The step of the next payload change still to come (the run's length if none)."""
        if self._next_change < len(self.payload_steps):
            return min(self.payload_steps[self._next_change][0], self.steps)
        return self.steps

    def changes_payload_before(self, stop: int) -> bool:
        """Whether a payload change is due at some step before `stop` (a caller's compiled chunk must end there)."""
        return self.next_payload_change() < min(stop, self.steps)

    def _measure(self) -> tuple[np.ndarray, np.ndarray]:
        """Plant.measure(), using up noise the compiled loop drew ahead first (same stream order)."""
        if self._noise is None or self._noise_pos >= len(self._noise):
            return self.plant.measure()
        p, row = self.plant, self._noise[self._noise_pos]
        self._noise_pos += 1
        q, dq = p.data.qpos[p.qpos_adr].copy(), p.data.qvel[p.dof_adr].copy()
        if p.options.q_noise_std > 0:
            q += row[0]
        if p.options.dq_noise_std > 0:
            dq += row[1]
        return q, dq

    def _noise_rows(self, rows: int) -> tuple[np.ndarray, np.ndarray]:
        """Encoder noise (q, dq) for the next `rows` steps, drawn from the plant's generator in the
        order Plant.measure draws it (q then dq, step by step; empty where the option is off).
        Rows a chunk does not use are kept for the next chunk or step()."""
        p = self.plant
        stds = (p.options.q_noise_std, p.options.dq_noise_std)
        empty = self._no_noise
        if stds[0] <= 0 and stds[1] <= 0:
            return empty, empty
        left = np.zeros((0, 2, p.n)) if self._noise is None else self._noise[self._noise_pos :]
        if len(left) < rows:
            noisy = [i for i, std in enumerate(stds) if std > 0]
            z = p.rng.standard_normal((rows - len(left), len(noisy), p.n))
            fresh = np.zeros((len(z), 2, p.n))
            for col, i in enumerate(noisy):
                fresh[:, i] = 0.0 + stds[i] * z[:, col]  # Generator.normal(0, std) is 0 + std * z
            left = np.concatenate([left, fresh])
        self._noise, self._noise_pos = left, 0
        return tuple(np.ascontiguousarray(left[:rows, i]) if stds[i] > 0 else empty for i in (0, 1))

    def step(self) -> None:
        """One physics step at index k; on a safety halt the command is recorded but not applied.
        The reference's last sample (k = N - 1) is measured, controlled and recorded like any other but
        not integrated (Plant.step(advance=False); the class docstring's "The last sample")."""
        if self._next_change < len(self.payload_steps):
            self._change_payload_due()
        k, plant, ctrl, rec = self.k, self.plant, self.controller, self._rec
        q, dq = self._measure()
        tau_cmd = ctrl(self._t[k], q, dq, self._qd[k], self._dqd[k])
        rec["q"][k] = q
        rec["dq"][k] = dq
        rec["tau_cmd"][k] = tau_cmd
        rec["domain_violation"][k] = ctrl.domain_violation
        if self.has_lambda:
            rec["lambda1"][k] = ctrl.lambda1
            rec["lambda2"][k] = ctrl.lambda2
        self.k = k + 1
        if ctrl.halted:  # the robot stops: nothing is applied at this step (zero rows)
            rec["tau"][k], rec["saturated"][k], rec["contact"][k] = 0.0, False, False
            return
        rec["tau"][k] = plant.step(tau_cmd, k != self._last)
        rec["saturated"][k] = plant.saturated
        rec["contact"][k] = plant.contact

    def run(self, steps: int | None = None) -> None:
        """Up to `steps` physics steps (default: to the end), stopping early when done."""
        stop = self.steps if steps is None else min(self.steps, self.k + steps)
        if self.compiled and not self.controller.halted:
            while self.k < stop:  # in segments that end where the payload changes
                self._change_payload_due()
                self._run_compiled(min(stop, self.next_payload_change()), None)
            return
        while self.k < stop and not self.controller.halted:
            self.step()

    def run_chunk(self, steps: int, events: EventRule) -> tuple[str | None, dict[str, int]]:
        """Up to `steps` physics steps judged by `events` (see EventRule); returns the cause that
        ended the chunk (None: it ran its steps or reached the end) and the number of steps of each
        kind in EVENTS. The compiled loop does it when `compiled`, else the same rule in Python."""
        stop = min(self.steps, self.k + int(steps))
        if self.compiled:
            return self._run_compiled_chunks(stop, events)
        counts = dict.fromkeys(EVENTS, 0)
        ctrl, qd, w1 = self.controller, self._qd, getattr(self.controller, "w1", None)
        while self.k < stop:
            k = self.k
            self.step()
            cause, q = None, self._rec["q"][k]
            if getattr(ctrl, "violated", bool(np.any(ctrl.domain_violation))):
                if w1 is not None and self._t[k] >= events.t_u and np.any(np.abs(q - qd[k]) >= w1):
                    counts["bound"] += 1
                    cause = "bound" if events.stop_on_bound else None
                else:
                    counts["domain"] += 1
                    cause = "domain" if events.stop_on_domain else None
            if self._rec["contact"][k]:
                counts["contact"] += 1
                cause = cause or "contact"
            if ctrl.halted or (events.halt_limit is not None and np.any(np.abs(q - qd[k]) > events.halt_limit)):
                counts["halt"] += 1
                cause = cause or "halt"
            if cause is not None:
                return cause, counts
        return None, counts

    def _run_compiled_chunks(self, stop: int, events: EventRule):
        """_run_compiled in segments that end where the payload changes (the change between them):
        the cause that ended the chunk and the steps of each kind over its segments."""
        if not self.payload_steps:
            return self._run_compiled(stop, events)
        total = dict.fromkeys(EVENTS, 0)
        while self.k < stop:
            self._change_payload_due()
            cause, counts = self._run_compiled(min(stop, self.next_payload_change()), events)
            for key, count in counts.items():
                total[key] += count
            if cause is not None:
                return cause, total
        return None, total

    def _run_compiled(self, stop: int, events: EventRule | None):
        """Steps k..stop-1 in ppc_gym.compiled's loop (judged by events, if given)."""
        k0, plant, ctrl = self.k, self.plant, self.controller
        if k0 >= stop:
            return None, dict.fromkeys(EVENTS, 0)
        q_noise, dq_noise, noisy = self.compiled_noise(stop)
        fixed, records, judging = self.compiled_constants(events)
        counts = np.zeros(4, dtype=np.int64)  # the steps of each kind in EVENTS
        k, code = self._run_ppc(
            *fixed,
            k0,
            stop,
            ctrl.w1,
            ctrl.w2,
            ctrl.a,
            ctrl.c,
            ctrl.t_u,
            plant.effort_limit,
            plant.torque_per_ctrl,
            plant.substeps,
            plant.options.command_delay,
            plant._tau_prev,
            q_noise,
            dq_noise,
            plant.saturated,
            *records,
            *judging,
            counts,
        )
        return self.compiled_chunk_done(k0, k, code, counts, noisy)

    def compiled_constants(self, events: EventRule | None) -> tuple[tuple, tuple, tuple]:
        """run_ppc's arguments that a caller may hold over a run (ppc_gym.envs' decision state): those
        that stay for the loop's life (model, data, views, addresses, reference), the records (allocated
        at the first reset, then kept) and those of the EventRule (a rule is frozen: made once per rule)."""
        if self._fixed_args is None:  # looked up once, not at every chunk
            self._fixed_args = self._compiled_fixed_args()
            self._run_ppc = fast.run_ppc
        if self._event_args is None or self._event_args[0] is not events:
            self._event_args = (events, self._compiled_event_args(events))
        return self._fixed_args, self._rec_args, self._event_args[1]

    def compiled_noise(self, stop: int) -> tuple[np.ndarray, np.ndarray, bool]:
        """run_ppc's encoder noise rows for steps k..stop-1 (empty where off), and whether there are any."""
        q_noise, dq_noise = self._noise_rows(stop - self.k)
        return q_noise, dq_noise, bool(q_noise.size or dq_noise.size)

    def compiled_chunk_done(
        self, k0: int, k: int, code: int, counts: np.ndarray, noisy: bool
    ) -> tuple[str | None, dict[str, int]]:
        """After run_ppc ran steps k0..k-1 with `code` and `counts` (here or in a caller's compiled call):
        the loop's step, noise rows, controller and plant as after the same Python steps; returns (cause,
        the steps of each kind in EVENTS). Raises ValueError for a torque command that is not finite, as
        Plant.step does."""
        plant, ctrl, rec = self.plant, self.controller, self._rec
        if noisy:
            self._noise_pos += k - k0  # the rows of the steps run are used up
        if code == fast.NONFINITE:
            raise ValueError(f"torque command must be finite, got {rec['tau_cmd'][k]}")
        self.k = k
        if k > k0:  # the controller and the plant look as after their last Python step
            ctrl._lambda1, ctrl._lambda2 = rec["lambda1"][k - 1].tolist(), rec["lambda2"][k - 1].tolist()
            ctrl._violation = rec["domain_violation"][k - 1].tolist()
            ctrl.violated = True in ctrl._violation
            plant.contact = bool(rec["contact"][k - 1])
        return fast.CAUSES[int(code)], dict(zip(EVENTS, counts.tolist()))

    def _compiled_fixed_args(self) -> tuple:
        """run_ppc's arguments that stay the same for the loop's life, in its order."""
        m, d, v = self.plant.model, self.plant.data, self._views
        return (
            m._address,
            d._address,
            d.qpos,
            d.qvel,
            d.ctrl,
            *self._adr,
            v.ncon,
            v.contact_ptr,
            v.arena_addr,
            v.arena,
            v.contact_stride,
            v.geom_offset,
            self.plant._robot_geom,
            self._t_ref,
            self._qd,
        )

    def _compiled_event_args(self, events: EventRule | None) -> tuple:
        """run_ppc's arguments of an EventRule (None: no judging), in its order; halt_limit as n floats."""
        if events is None:
            return False, 0.0, True, True, self._no_halt_limit
        halt_limit = (
            self._no_halt_limit
            if events.halt_limit is None
            else np.ascontiguousarray(np.broadcast_to(np.asarray(events.halt_limit, float), (self.plant.n,)))
        )
        return True, float(events.t_u), events.stop_on_bound, events.stop_on_domain, halt_limit

    def last(self, key: str):
        """The record of the last step for key (one of KEYS)."""
        return self._rec[key][self.k - 1]

    def records(self, key: str) -> np.ndarray:
        """The whole preallocated record of key (one of KEYS), live: rows 0..k-1 are the steps run so
        far, later rows are stale. No copy: for compiled readers such as the env's accounting."""
        return self._rec[key]

    def arrays(self, start: int = 0, stop: int | None = None, keys=KEYS) -> dict[str, np.ndarray]:
        """Records of steps start..stop-1 as arrays (N, n), or (N,) for contact (copies)."""
        stop = self.k if stop is None else min(stop, self.k)
        return {
            key: self._rec[key][start:stop].copy()
            for key in keys
            if self.has_lambda or key not in ("lambda1", "lambda2")
        }

    def trace(self) -> Trace:
        """Everything recorded so far as a Trace."""
        cut = slice(0, self.k)
        rec = self.arrays()
        ref = self.reference
        return Trace(
            t=ref.t[cut],
            qd=ref.q[cut],
            dqd=ref.dq[cut],
            q=rec["q"],
            dq=rec["dq"],
            tau=rec["tau"],
            tau_cmd=rec["tau_cmd"],
            saturated=rec["saturated"],
            domain_violation=rec["domain_violation"],
            contact=rec["contact"],
            lambda1=rec.get("lambda1"),
            lambda2=rec.get("lambda2"),
            halted=self.controller.halted,
            extra={"payload_steps": [list(change) for change in self.payload_steps]} if self.payload_steps else {},
        )


def _checked_payload_steps(payload_steps) -> tuple[tuple[int, float], ...]:
    """(control step, mass kg) pairs in increasing order of step; a ValueError names what was given."""
    try:
        changes = tuple((int(k), float(m)) for k, m in payload_steps)
    except (TypeError, ValueError):
        raise ValueError(f"payload_steps must be (control step, mass kg) pairs, got {payload_steps!r}"[:300]) from None
    steps = [k for k, _ in changes]
    if any(k < 0 for k in steps) or steps != sorted(steps) or any(int(k) != k for k, _ in payload_steps):
        raise ValueError(f"payload_steps must be whole steps >= 0 in increasing order, got steps {steps}")
    masses = [m for _, m in changes]
    if not all(0.0 <= m < float("inf") for m in masses):
        raise ValueError(f"payload_steps masses must be finite kg >= 0, got {masses}")
    return changes


def rollout(
    plant: Plant,
    controller: Controller,
    reference: Reference,
    q0=None,
    payload_kg: float = 0.0,
    seed: int | None = None,
    progress: bool = False,
    payload_steps=(),
) -> Trace:
    """Run the reference to its end (or to a safety halt) from rest at q0 (default q_d(0)); the payload
    changes at `payload_steps` ((control step, mass) pairs, ClosedLoop.reset)."""
    loop = ClosedLoop(plant, controller, reference)
    loop.reset(q0, payload_kg=payload_kg, seed=seed, payload_steps=payload_steps)
    if not progress:
        loop.run()
        return loop.trace()
    from ppc_gym import progress as bars

    with bars.bar(total=loop.steps, desc=f"{controller.name}", unit="step", unit_scale=True) as bar:
        while not loop.done:
            loop.run(1000)
            bar.update(loop.k - bar.n)
    return loop.trace()
