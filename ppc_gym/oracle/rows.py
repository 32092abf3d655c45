"""The limit as rows of the tuner comparison and as one printed line."""

from __future__ import annotations

from ppc_gym.design import T_END, T_U, VARIANTS  # the judged window [t_u, t_end] (s), the plant variants
from ppc_gym.oracle.problem import Limit
from ppc_gym.oracle.limits import physical_limits


def limit_rows(task_name: str, payloads, variants, t_u: float = T_U, t_end: float = T_END) -> list[dict]:
    """One row per plant variant x payload: the bracketed limit as the comparison shows it
    (tuner "limit"; worst_error_ratio is the replayed upper bound, an achievable value)."""
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise ValueError(f"variants must be among {sorted(VARIANTS)}, got {unknown}")
    rows = []
    for variant in variants:
        for payload, limit in zip(payloads, physical_limits(task_name, payloads, VARIANTS[variant], t_u, t_end)):
            rows.append(
                {
                    "tuner": "limit",
                    "variant": variant,
                    "payload_kg": float(payload),
                    "worst_error_ratio": limit.upper,
                    "lower": limit.lower,
                    "upper": limit.upper,
                    "gap": limit.gap,
                    "converged": limit.converged,
                    "window_s": [t_u, t_end],
                    "noise_ignored": VARIANTS[variant].q_noise_std > 0 or VARIANTS[variant].dq_noise_std > 0,
                }
            )
    return rows


def format_limit(limit: Limit) -> str:
    rel = f", {limit.gap / limit.upper:.0%}" if limit.upper > 1e-3 else ""
    starts = "; ".join(
        f"{s['start']} {s['value']:.6g}{'' if s['converged'] else ' (not converged)'}" for s in limit.starts
    )
    return (
        f"{limit.payload_kg:g} kg: {limit.lower:.4g} <= limit <= {limit.upper:.4g} (gap {limit.gap:.3g}{rel}; "
        f"solver {limit.solver_value:.4g}, {'converged' if limit.converged else 'NOT converged'}: "
        f"{limit.status}, {limit.wall_s:.1f} s; lower bound {limit.lower_method})"
        + (f"\n  starts: {starts}" if len(limit.starts) > 1 else "")
    )
