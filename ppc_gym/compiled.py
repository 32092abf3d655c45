"""The closed loop of the proposed PPC law compiled with numba: measure, law, saturation, command
delay, mj_step and recording, all in one machine-code loop over preallocated arrays.

The loop calls libmujoco's `mj_step` directly (the library the Python bindings load), so a
physics step costs what it costs in C and the loop around it a few percent. It transcribes
`ProposedPPC.__call__` and `Plant.step` operation for operation (same order, no fast-math), so
its trace equals the Python loop's bit for bit; tests/test_compiled.py holds the two equal.

Contacts are read from mjData in place: the offsets of `ncon` and of the `contact` pointer in the
mjData struct are found at start-up on a probe model (by matching the values the Python bindings
report) and checked, never assumed. If that check fails `available()` is False and the callers
keep the Python loop.
"""
from __future__ import annotations

import ctypes
import math
import os
from functools import lru_cache

import mujoco
import numpy as np

from ppc_gym.control.base import RATIO_MAX

try:
    import llvmlite.binding as _llvm
    import numba
    from numba import njit, types
except ImportError:  # numba is a dependency; without it the Python loop runs
    numba = None

# Event codes returned by `run_ppc` (the first step that ends a chunk) and their names.
NONE, BOUND, DOMAIN, CONTACT, HALT, NONFINITE = 0, 1, 2, 3, 4, 5
HALF_PI = 0.5 * math.pi
CAUSES = {NONE: None, BOUND: "bound", DOMAIN: "domain", CONTACT: "contact", HALT: "halt", NONFINITE: "nonfinite"}

# A box (4 contacts, one island) then spheres landing one by one: ncon differs from every other
# count in the header (islands, constraints) at some step.
_PROBE_XML = """<mujoco><worldbody><geom type="plane" size="5 5 .1"/>
<body pos="-2 0 .11"><freejoint/><geom type="box" size=".1 .1 .1"/></body>{}</worldbody></mujoco>""".format(
    "".join(f'<body pos="{i} 0 {0.12 + 0.05 * i}"><freejoint/><geom size=".1"/></body>' for i in range(4)))


def _u64(address: int) -> int:
    return ctypes.c_uint64.from_address(address).value


@lru_cache(maxsize=1)
def _layout() -> dict | None:
    """Offsets in mjData of the qpos, arena and contact pointers and of ncon, found on a probe model
    where spheres land on a plane one after another (ncon = 0, 1, 2, ...), or None if not found."""
    m = mujoco.MjModel.from_xml_string(_PROBE_XML)
    d = mujoco.MjData(m)
    base = d._address
    header = d.energy.ctypes.data - base  # the info header ends after energy (qpos and co. follow)
    qpos_field = [o for o in range(0, header + 64, 8)
                  if _u64(base + o) == d.qpos.ctypes.data and _u64(base + o + 8) == d.qvel.ctypes.data]
    if len(qpos_field) != 1:
        return None
    qpos_field = qpos_field[0]
    arena_field = qpos_field - 16  # buffer, arena, qpos (mjdata.h); checked below
    sizes = d.solver_fwdinv.ctypes.data + d.solver_fwdinv.nbytes - base  # the variable sizes follow
    ncon_candidates, contact_field, seen = None, None, set()
    for _ in range(2000):
        mujoco.mj_step(m, d)
        ints = np.ctypeslib.as_array((ctypes.c_int32 * (header // 4)).from_address(base))
        hits = set((np.flatnonzero(ints[sizes // 4:] == d.ncon) + sizes // 4).tolist())
        ncon_candidates = hits if ncon_candidates is None else ncon_candidates & hits
        seen.add(d.ncon)
        if d.ncon:
            contact = d.contact.dist.ctypes.data  # dist is mjContact's first field
            fields = [o for o in range(qpos_field + 8, qpos_field + 8 * 1000, 8) if _u64(base + o) == contact]
            arena = _u64(base + arena_field + 8)
            if len(fields) != 1 or not arena <= contact < arena + d.narena:
                return None
            if contact_field not in (None, fields[0]):
                return None
            contact_field = fields[0]
    if contact_field is None or len(seen) < 4 or not ncon_candidates or len(ncon_candidates) != 1:
        return None
    geom = d.contact.geom
    return {"ncon": 4 * ncon_candidates.pop(), "contact": contact_field, "arena": arena_field + 8,
            "contact_size": geom.strides[0], "geom_offset": geom.ctypes.data - d.contact.dist.ctypes.data}


class DataViews:
    """numpy views of one MjData's memory that the compiled loop reads: ncon, the contact pointer,
    the arena as int32 (where the contacts live). They stay valid while `data` lives."""

    def __init__(self, data: mujoco.MjData, layout: dict):
        base = data._address
        self.data = data  # keeps the memory alive
        self.ncon = np.ctypeslib.as_array((ctypes.c_int32 * 1).from_address(base + layout["ncon"]))
        self.contact_ptr = np.ctypeslib.as_array((ctypes.c_uint64 * 1).from_address(base + layout["contact"]))
        self.arena_addr = _u64(base + layout["arena"])
        self.arena = np.ctypeslib.as_array((ctypes.c_int32 * (data.narena // 4)).from_address(self.arena_addr))
        self.contact_stride = layout["contact_size"] // 4
        self.geom_offset = layout["geom_offset"] // 4
        if layout["contact_size"] % 4 or layout["geom_offset"] % 4:
            raise RuntimeError("mjContact layout is not int-aligned")


if numba is not None:
    _llvm.load_library_permanently(os.path.join(os.path.dirname(mujoco.__file__), f"libmujoco.so.{mujoco.__version__}"))
    # By symbol name, so that numba can cache the compiled loop (a ctypes pointer would be baked in).
    _mj_step = types.ExternalFunction("mj_step", types.void(types.intp, types.intp))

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
    def run_ppc(m_addr, d_addr, qpos, qvel, ctrl, qpos_adr, dof_adr, ctrl_adr,
                ncon, contact_ptr, arena_addr, arena, stride, geom_offset, robot_geom,
                t_ref, qd_ref, k0, k1, w1, w2, a, c, t_u, effort_limit, command_delay, tau_prev,
                q_noise, dq_noise, saturated_now,
                rec_q, rec_dq, rec_tau, rec_tau_cmd, rec_sat, rec_viol, rec_contact, rec_l1, rec_l2,
                check_events, t_judge, stop_on_bound, stop_on_domain, halt_limit, counts):
        """Physics steps k0..k1-1 of the PPC closed loop; returns (k, cause) with k the index after the
        last step run. With check_events, steps are judged as the env judges them (counts per
        cause: bound, domain, contact, halt) and the loop stops after the first terminating one."""
        n = qpos_adr.size
        tau_cmd = np.empty(n)
        tau = np.empty(n)
        for k in range(k0, k1):
            t = t_ref[k]
            al = 0.5 - 0.5 * math.cos(math.pi * t / t_u) if t < t_u else 1.0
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
                l1 = al * (qj - qd_ref[k, j])
                r1 = l1 / w1[j]
                out1 = abs(r1) >= RATIO_MAX
                if out1:
                    r1 = RATIO_MAX if r1 > 0 else -RATIO_MAX
                chi = math.tan(HALF_PI * r1)
                l2 = al * dqj + a[j] * chi
                r2 = l2 / w2[j]
                out2 = abs(r2) >= RATIO_MAX
                if out2:
                    r2 = RATIO_MAX if r2 > 0 else -RATIO_MAX
                half_angle = HALF_PI * r2
                cos = math.cos(half_angle)
                beta = 1.0 / (w2[j] * cos * cos)
                delta = math.tan(half_angle)
                tj = -c[j] * beta * delta
                tau_cmd[j] = tj
                rec_tau_cmd[k, j] = tj
                rec_l1[k, j] = l1
                rec_l2[k, j] = l2
                rec_viol[k, j] = out1 or out2
                violated = violated or out1 or out2
            for j in range(n):
                if not math.isfinite(tau_cmd[j]):
                    return k, NONFINITE  # Plant.step raises; the caller does so from here
            for j in range(n):  # Plant.step: clip to the effort limits, then the optional delay
                lim = effort_limit[j]
                tj = tau_cmd[j]
                tj = -lim if tj < -lim else (lim if tj > lim else tj)
                saturated_now[j] = tj != tau_cmd[j]
                rec_sat[k, j] = saturated_now[j]
                if command_delay:
                    tau[j] = tau_prev[j]
                    tau_prev[j] = tj
                else:
                    tau[j] = tj
                rec_tau[k, j] = tau[j]
                ctrl[ctrl_adr[j]] = tau[j]
            _mj_step(m_addr, d_addr)
            contact = _in_contact(ncon, contact_ptr, arena_addr, arena, stride, geom_offset, robot_geom)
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


def available() -> bool:
    """The compiled loop can run here (numba present, mjData layout found and checked)."""
    return numba is not None and _layout() is not None


def data_views(data: mujoco.MjData) -> DataViews:
    layout = _layout()
    if layout is None:
        raise RuntimeError("the compiled loop is not available: mjData layout not found")
    return DataViews(data, layout)
