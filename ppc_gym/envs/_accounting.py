"""The env's per-decision work compiled with numba: the per-physics-step accounting (reward, and
the running RMSTE, max |e|/w1 and saturation sums: `PPCTrackingEnv._account` without its ~30 numpy
calls), and the transformed errors and the observation (by the law's own compiled functions); the
action's checks, the clearance's skip test, the projection's grid arithmetic, and `decision`, which runs
a whole env decision (the compiled loop's steps included) in one call.

It gives the numbers of the numpy statement in `PPCTrackingEnv._account_numpy` bit for bit: the
sums follow numpy's own orders (pairwise along a contiguous row, as `np.sum` and `np.mean` do; row
after row down a column, as `np.sum(axis=0)` does), and no fast-math. tests/test_env_speed.py holds
the two paths equal. Imported on first use, as ppc_gym._kernels (numba's import costs ~0.5 s).
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, types
from numba.experimental import structref

from ppc_gym import _kernels
from ppc_gym._kernels import LAW, drop_stale_cache, run_ppc  # LAW: the law's own functions (ppc_gym.control.law)
from ppc_gym.compiled import NONFINITE

drop_stale_cache(__file__, _kernels.__file__)  # these kernels inline LAW and the compiled loop (decision)

_alpha, _chi, _lambda2 = LAW["alpha"], LAW["chi"], LAW["lambda2"]
# libmujoco's, loaded by _kernels; fromto (the last argument) NULL: only the distance
_mj_geom_distance = types.ExternalFunction(
    "mj_geomDistance", types.float64(types.intp, types.intp, types.intc, types.intc, types.float64, types.intp)
)
_mj_kinematics = types.ExternalFunction("mj_kinematics", types.void(types.intp, types.intp))

_BLOCK = 128  # numpy's PW_BLOCKSIZE: below it, 8 partial sums; above it, halves


@njit(cache=True, nogil=True)
def _block_sum(a, start, n):
    """numpy's pairwise_sum for n <= PW_BLOCKSIZE: a plain loop below 8, else 8 partial sums."""
    if n < 8:
        res = 0.0
        for i in range(start, start + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = 8
    while i < n - n % 8:
        p = start + i
        r0 += a[p]
        r1 += a[p + 1]
        r2 += a[p + 2]
        r3 += a[p + 3]
        r4 += a[p + 4]
        r5 += a[p + 5]
        r6 += a[p + 6]
        r7 += a[p + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[start + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def pairwise_sum(a, start, n):
    """np.sum(a[start:start + n]) for a contiguous float64 array, in numpy's order: blocks of at most
    PW_BLOCKSIZE, halves added as numpy's recursion adds them (walked with a stack here: numba's
    cache mishandles recursive functions)."""
    if n <= _BLOCK:
        return _block_sum(a, start, n)
    starts, sizes, stage = np.empty(64, np.int64), np.empty(64, np.int64), np.empty(64, np.int64)
    values = np.empty(64)
    top, depth = 0, 0  # top: entries on the call stack; depth: partial sums on the value stack
    starts[0], sizes[0], stage[0] = start, n, 0
    top = 1
    while top:
        i = top - 1
        size = sizes[i]
        half = size // 2
        half -= half % 8
        if stage[i] == 0 and size <= _BLOCK:
            values[depth] = _block_sum(a, starts[i], size)
            depth += 1
            top -= 1
        elif stage[i] < 2:  # call the left half, then the right half
            stage[i] += 1
            starts[top] = starts[i] if stage[i] == 1 else starts[i] + half
            sizes[top] = half if stage[i] == 1 else size - half
            stage[top] = 0
            top += 1
        else:  # both halves done: left + right
            depth -= 1
            values[depth - 1] = values[depth - 1] + values[depth]
            top -= 1
    return values[0]


@njit(cache=True, nogil=True)
def account(
    q, tau, saturated, q_d, t, k0, k1, w1, effort_limit, effort_weight, t_u, sum_sq, max_ratio, saturated_steps, rates
):
    """Physics steps k0..k1-1 of the records: returns (sum of the cost rates, any joint saturated);
    adds to sum_sq (e^2 per joint), saturated_steps, and raises max_ratio (|e|/w1 for t >= t_u) in
    place. rates: scratch of at least k1 - k0 entries."""
    n = w1.size
    ratio_sq = np.empty(n)
    effort_sq = np.empty(n)
    chunk_sq = np.zeros(n)
    chunk_max = np.full(n, -1.0)  # -1: no step judged yet
    any_saturated = False
    for k in range(k0, k1):
        judged = t[k] >= t_u
        for j in range(n):
            ratio = (q[k, j] - q_d[k, j]) / w1[j]
            ratio_sq[j] = ratio * ratio
            effort = tau[k, j] / effort_limit[j]
            effort_sq[j] = effort * effort
            e = ratio * w1[j]
            chunk_sq[j] += e * e
            if judged:
                size = abs(ratio)
                if size > chunk_max[j] or size != size:
                    chunk_max[j] = size
            if saturated[k, j]:
                saturated_steps[j] += 1.0
                any_saturated = True
        rates[k - k0] = pairwise_sum(ratio_sq, 0, n) / n + effort_weight * (pairwise_sum(effort_sq, 0, n) / n)
    for j in range(n):
        sum_sq[j] += chunk_sq[j]
        if chunk_max[j] >= 0.0 or chunk_max[j] != chunk_max[j]:  # np.maximum: NaN wins
            if chunk_max[j] > max_ratio[j] or chunk_max[j] != chunk_max[j]:
                max_ratio[j] = chunk_max[j]
    return pairwise_sum(rates, 0, k1 - k0), any_saturated


@njit(cache=True, nogil=True)
def transformed(q, dq, q_d, w1, a, t, t_u, alpha_dq, chi, lambda2):
    """ProposedPPC.transformed_errors at time t, into alpha_dq (alpha dq), chi and lambda2 per
    joint, by the law's functions; returns alpha(t)."""
    al = _alpha(t, t_u)
    for j in range(q.size):
        chi[j] = _chi(al * (q[j] - q_d[j]), w1[j])[0]
        alpha_dq[j] = al * dq[j]
        lambda2[j] = _lambda2(alpha_dq[j], a[j], chi[j])
    return al


@njit(cache=True, nogil=True)
def _clipped(value, limit):
    return -limit if value < -limit else (limit if value > limit else value)  # NaN stays NaN, as np.clip


@njit(cache=True, nogil=True)
def observation(q, dq, q_d, dq_d, w1, w2, lambda2, speed, coords, phase, al, limit, out):
    """PPCTrackingEnv._observation_numpy into out (float32): the rows of its table, clipped to +-limit."""
    n = q.size
    for j in range(n):
        out[j] = _clipped((q[j] - q_d[j]) / w1[j], limit)
        out[n + j] = _clipped(lambda2[j] / w2[j], limit)
        out[2 * n + j] = _clipped(dq[j] / speed[j], limit)
        out[3 * n + j] = _clipped(dq_d[j] / speed[j], limit)
    for i in range(3 * n):
        out[4 * n + i] = _clipped(coords[i], limit)
    out[7 * n] = _clipped(phase, limit)
    out[7 * n + 1] = _clipped(al, limit)


@njit(cache=True, nogil=True)
def links_within(m_addr, d_addr, pair_link, geom1, geom2, ask, floor, near):
    """near[i]: some pair of link i (pair_link) comes closer than floor by MuJoCo's mj_geomDistance,
    on the poses in d; only links with ask[i] are looked at (each pair asked up to floor only)."""
    near[:] = False
    for p in range(pair_link.size):
        i = pair_link[p]
        if ask[i] and not near[i] and _mj_geom_distance(m_addr, d_addr, geom1[p], geom2[p], floor, 0) < floor:
            near[i] = True


@njit(cache=True, nogil=True)
def links_in_doubt(
    m_addr,
    d_addr,
    qpos,
    qpos_adr,
    q,
    ref_q,
    ref_d,
    reach,
    geoms,
    xpos,
    xmat,
    ref_x,
    ref_r,
    rbound,
    pair_link,
    geom1,
    geom2,
    floor,
    mj_floor,
    ask,
    near,
):
    """Clearance.running_min's skip test in one call: ask[i] stays True for the links FCL must be
    asked about. Link i is skipped when ref_d[i] less reach[i] . |q - ref_q[i]| stays above floor,
    else when ref_d[i] less the motion of its points since (forward kinematics of q: |dc| +
    sqrt(3 - trace(R_ref^T R)) rbound) does, else when mj_geomDistance puts it at mj_floor or more.
    "Not above" rather than "below": a NaN asks. Returns whether any link is asked."""
    links, n = ref_d.size, q.size
    doubt = False
    for i in range(links):
        bound = ref_d[i]
        for j in range(n):
            bound -= reach[i, j] * abs(q[j] - ref_q[i, j])
        ask[i] = not bound > floor
        doubt = doubt or ask[i]
    if not doubt:
        return False
    for j in range(n):
        qpos[qpos_adr[j]] = q[j]
    _mj_kinematics(m_addr, d_addr)
    doubt = False
    for i in range(links):
        if ask[i]:
            g = geoms[i]
            shift, trace = 0.0, 0.0
            for axis in range(3):
                shift += (xpos[g, axis] - ref_x[i, axis]) ** 2
            for e in range(9):
                trace += xmat[g, e] * ref_r[i, e]
            moved = np.sqrt(shift) + np.sqrt(max(3.0 - trace, 0.0)) * rbound[g]
            ask[i] = not ref_d[i] - moved > floor
            doubt = doubt or ask[i]
    if not doubt or pair_link.size == 0:
        return doubt
    links_within(m_addr, d_addr, pair_link, geom1, geom2, ask, mj_floor, near)
    doubt = False
    for i in range(links):
        ask[i] = ask[i] and near[i]
        doubt = doubt or ask[i]
    return doubt


# ----- one env step in few calls (PPCTrackingEnv._decide_fast, _finish_fast): a numba call costs
# about 0.2-0.5 us per argument to dispatch, a numpy call about 1 us, so the per-decision work is
# gathered into three compiled calls around numpy's exp and log (numba's exp and log differ from
# numpy's in the last bit on some values, so the action <-> gain maps keep numpy's).
@njit(cache=True, nogil=True)
def decide(
    action, k, qpos, qvel, qpos_adr, dof_adr, ref_q, ref_t, t_u, w1, log_low, log_span, x, exponent, alpha_dq, chi
):
    """The action's checks and the projection's inputs in one call: x, the action as float64 clipped
    into [-1, 1]; exponent = log_low + 0.5 (x + 1) log_span, each gain's log (GainSpace.to_gains
    before its exp); alpha_dq and chi of the true state now against the reference's step k (as
    `transformed`). Returns -1 when some entry is not finite (x and the rest unset: the caller
    raises), 1 when some |entry| > 1, else 0."""
    clipped = 0
    for i in range(action.size):
        v = float(action[i])
        if not np.isfinite(v):
            return -1
        if abs(v) > 1.0:
            clipped = 1
        x[i] = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
    for i in range(x.size):
        exponent[i] = log_low[i] + 0.5 * (x[i] + 1.0) * log_span[i]
    al = _alpha(ref_t[k], t_u)
    for j in range(w1.size):
        chi[j] = _chi(al * (qpos[qpos_adr[j]] - ref_q[k, j]), w1[j])[0]
        alpha_dq[j] = al * qvel[dof_adr[j]]
    return clipped


@njit(cache=True, nogil=True)
def needs_projection(gains, changed, margin, alpha_dq, chi):
    """GainSpace.project's test of the gains (a, c, w2 flat): changed[j] where |lambda2_j| / margin
    > w2_j. Returns whether any joint needs the projection."""
    n = chi.size
    any_changed = False
    for j in range(n):
        need = abs(_lambda2(alpha_dq[j], gains[j], chi[j])) / margin
        changed[j] = need > gains[2 * n + j]
        any_changed = any_changed or changed[j]
    return any_changed


@njit(cache=True, nogil=True)
def inadmissible(gains, changed, margin, alpha_dq, chi, low, high, held):
    """needs_projection, and held = the gains clipped into [low, high] (GainSpace.to_action before
    its log)."""
    any_changed = needs_projection(gains, changed, margin, alpha_dq, chi)
    for i in range(gains.size):
        v = gains[i]
        held[i] = low[i] if v < low[i] else (high[i] if v > high[i] else v)
    return any_changed


@njit(cache=True, nogil=True)
def finish(
    qpos,
    qpos_adr,
    q,
    tau,
    saturated,
    k0,
    k1,
    k,
    sum_sq,
    max_ratio,
    saturated_steps,
    count,
    effort_weight,
    obs,
    q_d,
    dq_d,
    t,
    w1,
    effort_limit,
    t_u,
    rates,
    qvel,
    dof_adr,
    gains,
    gain_logs,
    log_low,
    log_span,
    speed,
    duration,
    limit,
    figures,
):
    """After a decision's physics steps: `account` of steps k0..k1-1, the observation at step k into
    obs (`transformed` and `observation`, the gain coordinates from gain_logs = log of the gains held
    in range, as GainSpace.to_action), and figures[0] = RMSTE, figures[1] = saturated fraction over
    `count` steps (RunningFigures.rmste, saturation_fraction). Returns (sum of the cost rates, any
    joint saturated, every entry of obs finite). The arguments go in the order PPCTrackingEnv keeps
    them: what changes per episode (the plant's qpos and its addresses first, which finish_and_skip
    reads), per decision, then what stays for the env's life."""
    total, any_saturated = account(
        q,
        tau,
        saturated,
        q_d,
        t,
        k0,
        k1,
        w1,
        effort_limit,
        effort_weight,
        t_u,
        sum_sq,
        max_ratio,
        saturated_steps,
        rates,
    )
    n = w1.size
    q_now, dq_now = np.empty(n), np.empty(n)
    for j in range(n):
        q_now[j], dq_now[j] = qpos[qpos_adr[j]], qvel[dof_adr[j]]
    alpha_dq, chi, lambda2 = np.empty(n), np.empty(n), np.empty(n)
    al = transformed(q_now, dq_now, q_d[k], w1, gains[:n], t[k], t_u, alpha_dq, chi, lambda2)
    coords = np.empty(3 * n)
    for i in range(3 * n):
        coords[i] = _clipped(2.0 * (gain_logs[i] - log_low[i]) / log_span[i] - 1.0, 1.0)
    observation(
        q_now, dq_now, q_d[k], dq_d[k], w1, gains[2 * n :], lambda2, speed, coords, t[k] / duration, al, limit, obs
    )
    finite = True
    for i in range(obs.size):
        finite = finite and np.isfinite(obs[i])
    for j in range(n):
        figures[0, j] = np.sqrt(sum_sq[j] / count) if count else 0.0
        figures[1, j] = saturated_steps[j] / count if count else saturated_steps[j]
    return total, any_saturated, finite


@njit(cache=True, nogil=True)
def _skip_test(skip, floor, mj_floor, qpos, qpos_adr):
    """Clearance.running_min's skip test (`links_in_doubt`) on the plant's configuration qpos[qpos_adr],
    with (skip, floor, mj_floor) = Clearance.compiled_skip's. Returns whether some link is in doubt
    (skip's ask marks them)."""
    q_now = np.empty(qpos_adr.size)
    for j in range(qpos_adr.size):
        q_now[j] = qpos[qpos_adr[j]]
    return links_in_doubt(
        skip[0],
        skip[1],
        skip[2],
        skip[3],
        q_now,
        skip[4],
        skip[5],
        skip[6],
        skip[7],
        skip[8],
        skip[9],
        skip[10],
        skip[11],
        skip[12],
        skip[13],
        skip[14],
        skip[15],
        floor,
        mj_floor,
        skip[16],
        skip[17],
    )


@njit(cache=True, nogil=True)
def finish_and_skip(skip, floor, mj_floor, *finish_args):
    """`finish(*finish_args)`, then the clearance's skip test (`_skip_test`) on the plant's configuration
    (finish's first two arguments: qpos and its addresses): one call less a decision. Returns finish's
    three values and whether some link is in doubt."""
    total, any_saturated, finite = finish(*finish_args)
    return total, any_saturated, finite, _skip_test(skip, floor, mj_floor, finish_args[0], finish_args[1])


# ----- GainSpace._nearest's arithmetic, elementwise as numpy's statements (no fast-math, the same order)
@njit(cache=True, nogil=True)
def grid_exponents(grid, xa, log_low, log_span, cand, exponent):
    """cand = grid then xa (np.append); exponent = log_low + 0.5 (cand + 1) log_span: a's log there."""
    n = grid.size
    for i in range(n):
        cand[i] = grid[i]
    cand[n] = xa
    for i in range(n + 1):
        exponent[i] = log_low + 0.5 * (cand[i] + 1.0) * log_span


@njit(cache=True, nogil=True)
def grid_needs(a, alpha_dq, chi, margin, need):
    """need = |lambda2(alpha dq, a, chi)| / margin at each a."""
    for i in range(a.size):
        need[i] = abs(_lambda2(alpha_dq, a[i], chi)) / margin


@njit(cache=True, nogil=True)
def nearest_on_grid(cand, log_need, xa, xw, log_low_w, log_span_w):
    """GainSpace._nearest_numpy on one grid, given numpy's log of the needs: each candidate's w2
    coordinate max(xw, 2 (log need - log_low_w) / log_span_w - 1) (np.maximum: NaN wins), admissible
    where <= 1, the nearest admissible one (first of equals, as np.argmin). Returns (any admissible,
    its index, its w2 coordinate); where none is, (False, index of the least needed coordinate (the
    first NaN, if any: np.argmin), 1.0)."""
    best_i, best_d, least_i, least = -1, np.inf, -1, np.inf
    for i in range(cand.size):
        coord = 2.0 * (log_need[i] - log_low_w) / log_span_w - 1.0
        if least_i < 0 or (least == least and (coord < least or coord != coord)):
            least_i, least = i, coord
        w = xw if xw >= coord else coord
        if w <= 1.0:
            da, dw = cand[i] - xa, w - xw
            d = da * da + dw * dw
            if best_i < 0 or d < best_d:
                best_i, best_d = i, d
    if best_i < 0:
        return False, least_i, 1.0
    coord = 2.0 * (log_need[best_i] - log_low_w) / log_span_w - 1.0
    return True, best_i, (xw if xw >= coord else coord)


# ----- an env decision in one call with one argument for what stays over an episode: numba unboxes each
# array argument at every call (~0.1 us each, ~80 of them for a decision), a StructRef at once
@structref.register
class DecisionStateType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class DecisionState(structref.StructRefProxy):
    """What `decision` reads that stays the same over an env's life (PPCTrackingEnv._decision_state)."""


structref.define_boxing(DecisionStateType, DecisionState)

STATE_FIELDS = ("fixed", "plant", "records", "judging", "counts", "gains", "alpha_dq", "chi", "last", "tail", "skip")


def decision_state(*values) -> DecisionState:
    """A DecisionState of STATE_FIELDS' values (its type made from theirs)."""
    typ = DecisionStateType([(name, numba.typeof(v)) for name, v in zip(STATE_FIELDS, values, strict=True)])
    return _new_state(typ, *values)


@njit(cache=True)
def _new_state(typ, fixed, plant, records, judging, counts, gains, alpha_dq, chi, last, tail, skip):
    st = structref.new(typ)
    st.fixed, st.plant, st.records, st.judging, st.counts = fixed, plant, records, judging, counts
    st.gains, st.alpha_dq, st.chi, st.last, st.tail, st.skip = gains, alpha_dq, chi, last, tail, skip
    return st


@njit(cache=True, nogil=True)
def decision(
    st, test, margin, changed, k0, stop, tau_prev, q_noise, dq_noise, stats, count, effort_weight, obs, floor, mj_floor
):
    """A whole env decision after its gains are set, in one call: when `test`, needs_projection of
    st.gains into changed (gains that need the projection return before any step runs), the compiled
    loop's steps k0..stop-1 (`run_ppc`: st.fixed, st.plant (w1, w2, a, c, t_u, effort limit, torque per
    ctrl, substeps, command delay, saturated), st.records and st.judging as ClosedLoop.compiled_constants
    gives them, st.counts zeroed first), then `finish` of the steps run (records q, tau, saturated;
    stats = (sum_sq, max_ratio, saturated_steps); count + steps run; st.tail) and the clearance's skip
    test (st.skip, floor, mj_floor). Returns (k, run_ppc's code, needs projection, sum of the cost rates,
    any joint saturated, obs finite, a link in doubt); a torque command that is not finite (NONFINITE)
    returns before the accounting."""
    if test and needs_projection(st.gains, changed, margin, st.alpha_dq, st.chi):
        return k0, 0, True, 0.0, False, True, False
    p, rec, counts = st.plant, st.records, st.counts
    counts[:] = 0
    k, code = run_ppc(
        *st.fixed,
        k0,
        stop,
        p[0],
        p[1],
        p[2],
        p[3],
        p[4],
        p[5],
        p[6],
        p[7],
        p[8],
        tau_prev,
        q_noise,
        dq_noise,
        p[9],
        *rec,
        *st.judging,
        counts,
    )
    if code == NONFINITE:
        return k, code, False, 0.0, False, True, False
    qpos, qpos_adr = st.fixed[2], st.fixed[5]
    total, any_saturated, finite = finish(
        qpos,
        qpos_adr,
        rec[0],
        rec[2],
        rec[4],
        k0,
        k,
        min(k, st.last),
        stats[0],
        stats[1],
        stats[2],
        count + k - k0,
        effort_weight,
        obs,
        *st.tail,
    )
    doubt = _skip_test(st.skip, floor, mj_floor, qpos, qpos_adr)
    return k, code, False, total, any_saturated, finite, doubt
