"""The numba kernels of `ppc_gym.compiled` (imported on first use: numba takes ~0.5 s to import,
which a process that never runs the compiled loop should not pay)."""

from __future__ import annotations

import math
import os
from types import FunctionType

import llvmlite.binding as _llvm
import mujoco
import numpy as np
from numba import njit, types

from ppc_gym._events import BOUND, CONTACT, DOMAIN, HALT, NONE, NONFINITE
from ppc_gym.control import law as _law_source


def _load_libmujoco() -> bool:
    """Make libmujoco's symbols (the library the bindings loaded) visible to numba's linker."""
    folder = os.path.dirname(mujoco.__file__)
    names = sorted(f for f in os.listdir(folder) if f.startswith(("libmujoco", "mujoco.dll")))
    for name in names:
        try:
            _llvm.load_library_permanently(os.path.join(folder, name))
            return True
        except RuntimeError:
            continue
    return False


if not _load_libmujoco():
    raise ImportError("no libmujoco library next to the mujoco bindings")


def drop_stale_cache(module_file: str, *sources: str) -> None:
    """numba's on-disk cache of a module checks that module's source stamp only, not law.py's, whose
    compiled functions its kernels inline (nor those of `sources`, other modules whose kernels it
    calls): entries older than law.py or a source are deleted, so an edit of one recompiles them (best
    effort: a cache folder that cannot be written is left as it is)."""
    law_mtime = max(os.stat(path).st_mtime for path in (_law_source.__file__, *sources))
    folder = os.path.join(os.path.dirname(module_file), "__pycache__")
    stem = os.path.splitext(os.path.basename(module_file))[0] + "."
    try:
        names = [n for n in os.listdir(folder) if n.startswith(stem) and n.endswith((".nbi", ".nbc"))]
        for name in names:
            path = os.path.join(folder, name)
            if os.stat(path).st_mtime < law_mtime:
                os.remove(path)
    except OSError:
        pass


drop_stale_cache(__file__)


def _compile_law() -> dict:
    """numba.njit applied to the law's own functions (ppc_gym.control.law), each compiled in a namespace
    where the law functions it calls are the compiled ones: one source for the Python and compiled loops
    (their cache entries are checked against law.py itself; this module's, by drop_stale_cache)."""
    namespace = dict(vars(_law_source))
    for name in _law_source.NUMBA_ORDER:
        source = getattr(_law_source, name)
        namespace[name] = njit(cache=True, nogil=True)(
            FunctionType(source.__code__, namespace, name, source.__defaults__)
        )
    return {name: namespace[name] for name in _law_source.NUMBA_ORDER}


LAW = _compile_law()  # the compiled law functions by name (tests/test_compiled.py holds them equal to law's)
alpha, joint_law = LAW["alpha"], LAW["joint_law"]

# By symbol name, so that numba can cache the compiled loop (a ctypes pointer would be baked in).
_mj_step = types.ExternalFunction("mj_step", types.void(types.intp, types.intp))
_mj_forward = types.ExternalFunction("mj_forward", types.void(types.intp, types.intp))


@njit(cache=True)
def _in_contact(ncon, contact_ptr, arena_addr, arena, stride, geom_offset, robot_geom) -> bool:
    """Plant._in_contact: any detected contact touches a robot geom."""
    n = ncon[0]
    if n == 0:
        return False
    first = (np.int64(contact_ptr[0]) - arena_addr) // 4 + geom_offset
    for i in range(n):
        j = first + i * stride
        if robot_geom[arena[j]] or robot_geom[arena[j + 1]]:
            return True
    return False


@njit(cache=True, nogil=True)
def replay(m_addr, d_addr, ctrl, ctrl_adr, tau):
    """Bare stepping in C: apply the rows of tau (already saturated) one mj_step each (the
    benchmarks' baseline, the physics alone)."""
    for k in range(tau.shape[0]):
        for j in range(ctrl_adr.size):
            ctrl[ctrl_adr[j]] = tau[k, j]
        _mj_step(m_addr, d_addr)


@njit(cache=True, nogil=True)  # nogil: batches run one MjData per thread (ppc_gym.batch)
def run_ppc(
    m_addr,
    d_addr,
    qpos,
    qvel,
    ctrl,
    qpos_adr,
    dof_adr,
    ctrl_adr,
    ncon,
    contact_ptr,
    arena_addr,
    arena,
    stride,
    geom_offset,
    robot_geom,
    t_ref,
    qd_ref,
    k0,
    k1,
    w1,
    w2,
    a,
    c,
    t_u,
    effort_limit,
    torque_per_ctrl,
    substeps,
    command_delay,
    tau_prev,
    q_noise,
    dq_noise,
    saturated_now,
    rec_q,
    rec_dq,
    rec_tau,
    rec_tau_cmd,
    rec_sat,
    rec_viol,
    rec_contact,
    rec_l1,
    rec_l2,
    check_events,
    t_judge,
    stop_on_bound,
    stop_on_domain,
    halt_limit,
    counts,
):
    """Control steps k0..k1-1 of the PPC closed loop (each `substeps` physics steps with the command
    held); returns (k, cause) with k the index after the last step run. With check_events, steps are judged as the env judges them (counts per
    cause: bound, domain, contact, halt) and the loop stops after the first terminating one. The
    reference's last sample (k = len(t_ref) - 1) is measured, controlled and recorded but not
    integrated: mj_forward instead of mj_step, for its contacts (as Plant.step(advance=False);
    ppc_gym.rollout.ClosedLoop's docstring, "The last sample")."""
    n = qpos_adr.size
    last = t_ref.shape[0] - 1
    tau_cmd = np.empty(n)
    tau = np.empty(n)
    for k in range(k0, k1):
        t = t_ref[k]
        al = alpha(t, t_u)
        violated = False
        for j in range(n):
            qj = qpos[qpos_adr[j]]
            dqj = qvel[dof_adr[j]]
            if q_noise.shape[0]:
                qj += q_noise[k - k0, j]
            if dq_noise.shape[0]:
                dqj += dq_noise[k - k0, j]
            rec_q[k, j] = qj
            rec_dq[k, j] = dqj
            tj, l1, l2, outside = joint_law(al, qj - qd_ref[k, j], dqj, w1[j], w2[j], a[j], c[j])
            tau_cmd[j] = tj
            rec_tau_cmd[k, j] = tj
            rec_l1[k, j] = l1
            rec_l2[k, j] = l2
            rec_viol[k, j] = outside
            violated = violated or outside
        for j in range(n):
            if not math.isfinite(tau_cmd[j]):
                return k, NONFINITE  # Plant.step raises; the caller does so from here
        for j in range(n):  # Plant.step: clip to the effort limits, then the optional delay
            lim = effort_limit[j]
            tj = tau_cmd[j]
            tj = -lim if tj < -lim else (lim if tj > lim else tj)
            saturated_now[j] = tj != tau_cmd[j]
            rec_sat[k, j] = saturated_now[j]
            if command_delay:  # Plant.step: tau_prev holds the commands on their way, oldest first
                tau[j] = tau_prev[0, j]
                for i in range(command_delay - 1):
                    tau_prev[i, j] = tau_prev[i + 1, j]
                tau_prev[command_delay - 1, j] = tj
            else:
                tau[j] = tj
            rec_tau[k, j] = tau[j]
            ctrl[ctrl_adr[j]] = tau[j] / torque_per_ctrl[j]  # Plant.step: joint torque to ctrl
        contact = False
        if k == last:  # Plant.step(advance=False): nothing past the reference is simulated
            _mj_forward(m_addr, d_addr)
            contact = _in_contact(ncon, contact_ptr, arena_addr, arena, stride, geom_offset, robot_geom)
        else:
            for _ in range(substeps):  # Plant.step: the command is held over the physics substeps
                _mj_step(m_addr, d_addr)
                contact = contact or _in_contact(ncon, contact_ptr, arena_addr, arena, stride, geom_offset, robot_geom)
        rec_contact[k] = contact
        if check_events:
            cause = NONE
            if violated:  # as PPCTrackingEnv._run: the flag pre-filters the exact bound test
                broken = False
                if t >= t_judge:
                    for j in range(n):
                        if abs(rec_q[k, j] - qd_ref[k, j]) >= w1[j]:
                            broken = True
                if broken:
                    counts[0] += 1
                    if stop_on_bound:
                        cause = BOUND
                else:
                    counts[1] += 1
                    if stop_on_domain:
                        cause = DOMAIN
            if contact:
                counts[2] += 1
                if cause == NONE:
                    cause = CONTACT
            if halt_limit.size:
                for j in range(n):
                    if abs(rec_q[k, j] - qd_ref[k, j]) > halt_limit[j]:
                        counts[3] += 1
                        if cause == NONE:
                            cause = HALT
                        break
            if cause != NONE:
                return k + 1, cause
    return k1, NONE
