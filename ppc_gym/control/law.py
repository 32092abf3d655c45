"""The proposed PPC law once (docs/method.md, "The proposed law"): small scalar functions of one joint.

    alpha   = 1/2 - 1/2 cos(pi t / t_u)  (t < t_u), 1 after
    lambda1 = alpha e,                   e = q - q_d
    chi     = tan(pi lambda1 / (2 w1))
    lambda2 = alpha dq + a chi           (= alpha dq - theta, theta = -a chi)
    tau     = -c beta delta,             beta = 1 / (w2 cos^2(pi lambda2 / (2 w2))), delta = tan(pi lambda2 / (2 w2))

Every caller uses these: `ProposedPPC` (the Python loop), the env's projection of actions, the plots, and
the compiled loop, where `ppc_gym._kernels` applies numba.njit to these same functions. So they use only
`math`, floats and each other (numba compiles the functions a law function calls before it: see
`NUMBA_ORDER`), and the operations keep one order: the compiled and Python loops agree bit for bit.

Outside the domain (|lambda1| >= w1 or |lambda2| >= w2) tan is undefined: the ratio is held at
+-RATIO_MAX, the torque stays finite, and the `outside` flag says so.
"""

from __future__ import annotations

import math

import numpy as np

# Largest |ratio| of a transformed error to its bound that the law evaluates: tan stays finite
# (tan(pi/2 * RATIO_MAX) ~ 6.4e3) and the torque saturates at the plant instead.
RATIO_MAX = 0.9999
HALF_PI = 0.5 * math.pi
# s: the ramp time of alpha when a gain set gives none; the paper gives no value, and the t_u sweep
# (docs/case1.md, "Start-up") chose this one. Recorded in every results.json.
DEFAULT_T_U = 0.1


def alpha(t: float, t_u: float) -> float:
    """The error tuning function: 0 at t = 0, rising smoothly to 1 at t = t_u, and 1 after."""
    return 0.5 - 0.5 * math.cos(math.pi * t / t_u) if t < t_u else 1.0


def guard(ratio: float) -> tuple[float, bool]:
    """(ratio held inside +-RATIO_MAX, whether it was outside): the law's domain guard."""
    if abs(ratio) >= RATIO_MAX:
        return (RATIO_MAX if ratio > 0 else -RATIO_MAX), True
    return ratio, False


def chi(lambda1: float, w1: float) -> tuple[float, bool]:
    """(chi = tan(pi lambda1 / (2 w1)), outside): the first transformed error, guarded."""
    ratio, outside = guard(lambda1 / w1)
    return math.tan(HALF_PI * ratio), outside


def lambda2(alpha_dq: float, a: float, chi_j: float) -> float:
    """The second transformed error alpha dq + a chi, given alpha_dq = alpha(t) * dq (plain arithmetic:
    numpy arrays work too, as in the env's projection over candidate gains)."""
    return alpha_dq + a * chi_j


def torque(lambda2_j: float, w2: float, c: float) -> tuple[float, bool]:
    """(tau = -c beta delta, outside), with beta = 1 / (w2 cos^2(h)), delta = tan(h), h = pi lambda2 / (2 w2)."""
    ratio, outside = guard(lambda2_j / w2)
    half_angle = HALF_PI * ratio
    cos = math.cos(half_angle)
    beta = 1.0 / (w2 * cos * cos)
    delta = math.tan(half_angle)
    return -c * beta * delta, outside


def joint_law(alpha_t: float, e: float, dq: float, w1: float, w2: float, a: float, c: float):
    """One joint at one step: (tau, lambda1, lambda2, outside) for the error e = q - q_d and velocity dq."""
    lambda1 = alpha_t * e
    chi_j, outside1 = chi(lambda1, w1)
    lambda2_j = lambda2(alpha_t * dq, a, chi_j)
    tau, outside2 = torque(lambda2_j, w2, c)
    return tau, lambda1, lambda2_j, outside1 or outside2


# The order in which numba compiles the functions above: each after those it calls.
NUMBA_ORDER = ("alpha", "guard", "chi", "lambda2", "torque", "joint_law")


# ----- over arrays (plots, notebooks, the env's per-decision work; not the per-step hot path) -----------
def alpha_curve(t, t_u: float) -> np.ndarray:
    """alpha at every time of t (an array or a scalar, returned as an array)."""
    return np.vectorize(alpha, otypes=[float])(t, t_u)


def chis(lambda1, w1) -> np.ndarray:
    """chi per joint (guarded)."""
    return np.array(
        [
            chi(l1, w)[0]
            for l1, w in zip(np.asarray(lambda1, float).tolist(), np.broadcast_to(w1, np.shape(lambda1)).tolist())
        ]
    )


def law_over_joints(t: float, q, dq, q_d, w1, w2, a, c, t_u: float):
    """The law for every joint at once: arrays (tau, lambda1, lambda2, outside)."""
    alpha_t = alpha(float(t), float(t_u))
    e = (np.asarray(q, float) - q_d).tolist()
    n = len(e)
    columns = zip(
        *(
            joint_law(alpha_t, ej, dqj, w1j, w2j, aj, cj)
            for ej, dqj, w1j, w2j, aj, cj in zip(
                e, *(np.broadcast_to(np.asarray(v, float), (n,)).tolist() for v in (dq, w1, w2, a, c))
            )
        )
    )
    tau, lambda1, lambda2_, outside = (np.array(col) for col in columns)
    return tau, lambda1, lambda2_, outside.astype(bool)
