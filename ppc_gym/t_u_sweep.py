"""Evidence for the default ramp time t_u of the proposed law: Case 1 with the paper's gains,
for several t_u and payloads. Prints a table; rerun with `python -m ppc_gym.t_u_sweep`."""

from __future__ import annotations

import argparse
from dataclasses import replace

from ppc_gym.experiment import resolve_gains, run
from ppc_gym.tasks import load_task


def sweep(task_name: str = "case1", t_us=(0.1, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0), payloads=(0.0, 1.8)) -> list[dict]:
    task = load_task(task_name)
    base = resolve_gains(task, "ppc")
    rows = []
    for payload in payloads:
        for t_u in t_us:
            gains = replace(base, values={**base.values, "t_u": float(t_u)})
            res, trace = run(task, gains, payload_kg=payload)
            after = trace.t >= t_u
            rows.append(
                {
                    "t_u": t_u,
                    "payload_kg": payload,
                    "worst_ratio": max(res["max_error_ratio"]),
                    "time_outside_s": sum(res["time_outside_bounds_s"]),
                    "sat_fraction_max": max(res["saturation_fraction"]),
                    "sat_after_t_u": float(trace.saturated[after].any(axis=1).mean()),
                    "rmste_S0": res["rmste"][0],
                    "rmste_mean": sum(res["rmste"]) / len(res["rmste"]),
                    "lambda2_left": bool(any(res["domain_violation"])),
                }
            )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--task", default="case1")
    args = parser.parse_args()
    print(
        f"{'t_u':>5} {'kg':>4} {'worst|e|/w1':>11} {'t out(s)':>8} {'sat max':>7} {'sat>t_u':>7} "
        f"{'RMSTE S0':>8} {'RMSTE avg':>9} {'domain left':>11}"
    )
    for r in sweep(args.task):
        print(
            f"{r['t_u']:5.2f} {r['payload_kg']:4.1f} {r['worst_ratio']:11.3f} {r['time_outside_s']:8.3f} "
            f"{r['sat_fraction_max']:7.3f} {r['sat_after_t_u']:7.3f} {r['rmste_S0']:8.4f} {r['rmste_mean']:9.4f} "
            f"{str(r['lambda2_left']):>11}"
        )


if __name__ == "__main__":
    main()
