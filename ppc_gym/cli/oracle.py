"""`ppc-gym oracle`: the physical limit of a task's start-up, bracketed, per payload (`ppc_gym.oracle`, imported
when the command runs, as the oracle extra is needed there only; cached on disk)."""

from __future__ import annotations

import json

from ppc_gym.atomic import write_text
from ppc_gym.cli.args import _add_delay_flag, _at_least, _floats, _nonempty, _whole
from ppc_gym.design import T_END, T_U
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.tasks import load_task


def cmd_oracle(args) -> int:
    """The physical limit of a task's start-up, bracketed, per payload (cached on disk)."""
    from ppc_gym.oracle import format_limit, physical_limits  # the oracle extra (casadi): only where asked for

    if not args.t_end > args.t_u:
        raise ValueError(f"--t-end must exceed --t-u (s), got --t-u {args.t_u:g}, --t-end {args.t_end:g}")
    task = load_task(args.task)
    for payload in args.payload:  # named by its flag, before any solve
        task.payload(payload, "--payload")
    options = PlantOptions(command_delay=args.command_delay)
    if task.pick is not None:  # a pick task: the limit of its grasp and release (ppc_gym.oracle_pick)
        return _load_steps(args, task, options)
    print(
        f"{args.task}: smallest worst |e|/w1 over t in [{args.t_u:g}, {args.t_end:g}] s any torques within the "
        f"effort limits can reach from rest at q_d(0){' (command delay)' if args.command_delay else ''}; "
        f"solved from the heaviest payload down, each warm from the last"
    )
    limits = physical_limits(
        args.task,
        args.payload,
        options,
        t_u=args.t_u,
        t_end=args.t_end,
        use_cache=not args.no_cache,
        multistart=args.multistart,
        random_starts=args.random_starts,
        report=lambda limit: print(format_limit(limit), flush=True),
    )
    if args.out:
        write_text(args.out, json.dumps([lim.summary() for lim in limits], indent=2))
        print(f"wrote {args.out}")
    return 0 if all(lim.converged for lim in limits) else 1


def _load_steps(args, task, options: PlantOptions) -> int:
    """`ppc-gym oracle` on a pick task: per mass, the limit of the window after its grasp and its release."""
    from ppc_gym.oracle_pick import EVENTS, WINDOW_S, cached_load_step_limit, load_step_limit

    print(
        f"{args.task}: smallest worst |e|/w1 over the {WINDOW_S:g} s after each grasp and release that any torques "
        f"within the effort limits reach from the reference at the step{' (command delay)' if args.command_delay else ''}"
    )
    solve = load_step_limit if args.no_cache else cached_load_step_limit
    rows = []
    for mass in args.payload:
        for event in EVENTS:
            row = solve(task, mass, event, options)
            rows.append(row)
            state = "converged" if row["converged"] else "NOT converged"
            print(
                f"{mass:g} kg, {event} at {row['step_s']:.3f} s: {row['upper']:.6f} [lower bound {row['lower']:g}], {state}"
            )
    if args.out:
        write_text(args.out, json.dumps(rows, indent=2))
        print(f"wrote {args.out}")
    return 0 if all(row["converged"] for row in rows) else 1


def add(sub) -> None:
    p = sub.add_parser(
        "oracle",
        help="the physical limit: the start-up error no torque sequence within the effort "
        "limits can beat, bracketed (trajectory optimisation; needs the oracle extra)",
    )
    p.add_argument("task", type=_nonempty, help="case1, case2, an env id or a task YAML file")
    p.add_argument("--payload", type=_floats, default=[0.0], help="comma-separated payloads, kg (default: 0)")
    p.add_argument(
        "--t-u", type=_at_least(0), default=T_U, help=f"errors are judged from this time, s (default: {T_U:g})"
    )
    p.add_argument(
        "--t-end", type=_at_least(0, strict=True), default=T_END, help=f"... to this time, s (default: {T_END:g})"
    )
    _add_delay_flag(p)
    p.add_argument("--no-cache", action="store_true", help="recompute instead of reading the disk cache")
    p.add_argument(
        "--multistart",
        action="store_true",
        help="also solve every payload from the cold start and keep "
        "the better optimum (evidence of a global one; slower)",
    )
    p.add_argument(
        "--random-starts",
        type=_whole(0),
        default=0,
        metavar="K",
        help="also solve every payload cold from K random starts that swing the arm before t_u, "
        "keep the best, and list every start's value (evidence of a global optimum; K times slower)",
    )
    p.add_argument("--out", type=_nonempty, help="also write the limits as JSON to this file")
    p.set_defaults(func=cmd_oracle, out_is_file=True)
