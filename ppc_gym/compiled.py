"""The closed loop of the proposed PPC law compiled with numba: measure, law, saturation, command
delay, mj_step and recording, all in one machine-code loop over preallocated arrays.

The loop calls libmujoco's `mj_step` directly (the library the Python bindings load), so a
physics step costs what it costs in C and the loop around it a few percent. Its law is
ppc_gym.control.law compiled (the functions `ProposedPPC` calls), and it transcribes `Plant.step`
operation for operation (same order, no fast-math), so its trace equals the Python loop's bit for
bit; tests/test_compiled.py holds the two equal.

Contacts are read from mjData in place: the offsets of `ncon` and of the `contact` pointer in the
mjData struct are found at start-up on a probe model (by matching the values the Python bindings
report) and checked, never assumed. If that check fails `available()` is False and the callers
keep the Python loop.

The kernels live in `ppc_gym._kernels`, imported on first use (`kernels()`): numba's import
costs about half a second, which processes that never run the compiled loop do not pay.

No control callback is installed (mjcb_control is global to the process): the law runs in the
loop around mj_step. A MuJoCo fatal error inside mj_step (mju_error, e.g. an exhausted arena),
which the Python bindings turn into mujoco.FatalError, cannot unwind through compiled frames and
ends the process; the arm models here stay far from such limits.
"""

from __future__ import annotations

import ctypes
import warnings
from functools import lru_cache

import mujoco
import numpy as np

# Event codes returned by `run_ppc` (the first step that ends a chunk) and their names.
from ppc_gym._events import BOUND, CAUSES, CONTACT, DOMAIN, HALT, NONE, NONFINITE  # noqa: F401

# A box (4 contacts, one island) then spheres landing one by one: ncon differs from every other
# count in the header (islands, constraints) at some step.
_PROBE_XML = """<mujoco><worldbody><geom type="plane" size="5 5 .1"/>
<body pos="-2 0 .11"><freejoint/><geom type="box" size=".1 .1 .1"/></body>{}</worldbody></mujoco>""".format(
    "".join(f'<body pos="{i} 0 {0.12 + 0.05 * i}"><freejoint/><geom size=".1"/></body>' for i in range(4))
)


def _u64(address: int) -> int:
    return ctypes.c_uint64.from_address(address).value


PROBE_TRIES = 8


@lru_cache(maxsize=1)
def _layout() -> dict | None:
    """Offsets in mjData of the qpos, arena and contact pointers and of ncon (see `_probe`), or None if
    not found. A probe can be fooled by what its memory happens to hold (about 1 in 25 found another field
    holding the contact pointer's value, more often in a forked worker, which then ran every run in Python,
    4x slower): it is tried afresh until one succeeds (successes agree: tests/test_compiled.py)."""
    found = None
    for _ in range(PROBE_TRIES):
        found = _probe()
        if found is not None:
            return found
    return None


def _probe() -> dict | None:
    """The offsets found on a probe model where spheres land on a plane one after another (ncon = 0, 1,
    2, ...), or None if not found unambiguously."""
    m = mujoco.MjModel.from_xml_string(_PROBE_XML)
    d = mujoco.MjData(m)
    base = d._address
    header = d.energy.ctypes.data - base  # the info header ends after energy (qpos and co. follow)
    words = _view(ctypes.c_uint64, base, header // 8 + 1008)  # the header and 1000 pointer fields
    qpos_field = [
        8 * int(i) for i in np.flatnonzero(words[:-1] == d.qpos.ctypes.data) if words[i + 1] == d.qvel.ctypes.data
    ]
    if len(qpos_field) != 1:
        return None
    qpos_field = qpos_field[0]
    arena_field = qpos_field - 8  # buffer, arena, qpos (mjdata.h); checked below
    sizes = (d.solver_fwdinv.ctypes.data + d.solver_fwdinv.nbytes - base) // 4  # the variable sizes follow
    ints = _view(ctypes.c_int32, base, header // 4)
    ncon_candidates, contact_field, seen = None, None, set()
    for _ in range(1000):
        mujoco.mj_step(m, d)
        hits = set((np.flatnonzero(ints[sizes:] == d.ncon) + sizes).tolist())
        ncon_candidates = hits if ncon_candidates is None else ncon_candidates & hits
        seen.add(d.ncon)
        if d.ncon:
            contact = d.contact.dist.ctypes.data  # dist is mjContact's first field
            if contact_field is None:
                fields = np.flatnonzero(words[qpos_field // 8 + 1 :] == contact)
                if len(fields) != 1:
                    return None
                contact_field = qpos_field + 8 * (int(fields[0]) + 1)
            arena = _u64(base + arena_field)
            if _u64(base + contact_field) != contact or not arena <= contact < arena + d.narena:
                return None
        if len(seen) >= 4 and len(ncon_candidates) == 1:
            break
    if contact_field is None or len(seen) < 4 or not ncon_candidates or len(ncon_candidates) != 1:
        return None
    geom = d.contact.geom
    return {
        "ncon": 4 * ncon_candidates.pop(),
        "contact": contact_field,
        "arena": arena_field,
        "contact_size": geom.strides[0],
        "geom_offset": geom.ctypes.data - d.contact.dist.ctypes.data,
    }


def _view(ctype, address: int, count: int) -> np.ndarray:
    return np.ctypeslib.as_array((ctype * count).from_address(address))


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


@lru_cache(maxsize=1)
def kernels():
    """The module of numba kernels (run_ppc, replay), or None where numba or libmujoco is missing."""
    try:
        from ppc_gym import _kernels
    except ImportError:
        return None
    return _kernels


@lru_cache(maxsize=1)
def available() -> bool:
    """The compiled loop can run here (numba and libmujoco found, mjData layout found and checked); where it
    cannot, a warning says why, once: every run then takes the Python loop, 3.5-5x slower."""
    missing = "mjData's layout (its probe failed)" if _layout() is None else None
    if missing is None and kernels() is None:
        missing = "numba or libmujoco"
    if missing is not None:
        warnings.warn(f"ppc_gym's compiled loop is unavailable: no {missing}; runs take the Python loop", stacklevel=2)
    return missing is None


def __getattr__(name: str):  # compiled.run_ppc / compiled.replay: the kernels, imported on first use
    if name in ("run_ppc", "replay") and kernels() is not None:
        return getattr(kernels(), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def data_views(data: mujoco.MjData) -> DataViews:
    layout = _layout()
    if layout is None:
        raise RuntimeError("the compiled loop is not available: mjData layout not found")
    return DataViews(data, layout)
