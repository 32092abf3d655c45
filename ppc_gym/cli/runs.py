"""`ppc-gym run`, `compare` and `sweep`: one controller on a task, several controllers x payloads, and a
payload sweep (`ppc_gym.runs.run_one` and `compare`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ppc_gym.cli.args import _add_common_flags, _finite, _floats, _names, _nonempty, _whole, plant_options
from ppc_gym.cli.output import compare_table, output_dir, table
from ppc_gym.runs import compare, run_one
from ppc_gym.tasks import load_task


def cmd_run(args) -> int:
    task = load_task(args.task)
    payload = task.payload_kg if args.payload is None else task.payload(args.payload, "--payload")
    controller = args.controller or ("ppc" if args.gains is None else None)
    name = controller or Path(args.gains).stem
    with output_dir(args, Path("runs") / task.name / f"{name}_{payload:g}kg_seed{args.seed}") as out:
        results = run_one(task, controller, args.gains, payload, args.seed, out, options=plant_options(args))
    print(table(results))
    print(f"wrote {out}: results.json, trace.npz, " + ", ".join(sorted(p.name for p in out.glob("*.png"))))
    return 0


def cmd_compare(args) -> int:
    task = load_task(args.task)
    for payload in args.payload or ():  # named by its flag, before any run
        task.payload(payload, "--payload")
    with output_dir(args, Path("runs") / f"compare_{task.name}") as out:
        rows = compare(args.task, args.controllers, args.payload, out, seed=args.seed, options=plant_options(args))
    print(compare_table(rows))
    print(f"wrote {len(rows)} run folders, summary.csv and figures under {out}")
    return 0


def cmd_sweep(args) -> int:
    task = load_task(args.task)
    heaviest = args.max
    if heaviest is None:  # the arm's rated payload (Baxter's 2.2 kg, from its task file)
        heaviest = task.max_payload_kg
        if not math.isfinite(heaviest):
            raise ValueError(f"task {args.task} declares no max_payload_kg: give the sweep's --max (kg)")
    task.payload(args.min, "--min")
    task.payload(heaviest, "--max")
    if not args.min < heaviest:
        raise ValueError(f"a sweep needs --min < --max (kg), got --min {args.min:g}, --max {heaviest:g}")
    payloads = np.round(np.linspace(args.min, heaviest, args.points), 4).tolist()  # floats, for messages
    with output_dir(args, Path("runs") / f"sweep_{args.task}") as out:
        rows = compare(args.task, args.controllers, payloads, out, seed=args.seed, options=plant_options(args))
    print(compare_table(rows))
    print(f"wrote {out}/payload_sweep.png and summary.csv")
    return 0


def add(sub) -> None:
    """The three commands' parsers."""
    p = sub.add_parser("run", help="run one controller on a task and write its run folder")
    p.add_argument("task", type=_nonempty, help="case1, case2, case3, an env id, or a task YAML file")
    p.add_argument("--controller", type=_nonempty, help="ppc, pid, funnel, or a gain set's name (default: ppc)")
    p.add_argument("--gains", type=_nonempty, help="a gain-set YAML file or a shipped set's name")
    p.add_argument("--payload", type=_finite, help="payload at the hand, kg (default: the task's)")
    _add_common_flags(p, "run folder (default: runs/TASK/CONTROLLER_PAYLOADkg_seedN)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("compare", help="several controllers x payloads on one task, with summary.csv")
    p.add_argument("task", type=_nonempty)
    p.add_argument("--controllers", type=_names, default=["ppc", "pid", "funnel"])
    p.add_argument("--payload", type=_floats, help="comma-separated payloads in kg (default: the task's)")
    _add_common_flags(p, "output folder (default: runs/compare_TASK)")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("sweep", help="payload sweep: max |e|/w1 against payload per controller")
    p.add_argument("task", type=_nonempty)
    p.add_argument("--controllers", type=_names, default=["ppc", "pid", "funnel"])
    p.add_argument("--min", type=_finite, default=0.0)
    p.add_argument("--max", type=_finite, help="heaviest payload, kg (default: the task's max_payload_kg)")
    p.add_argument("--points", type=_whole(2), default=12, help="payloads from --min to --max (default: 12)")
    _add_common_flags(p, "output folder (default: runs/sweep_TASK)")
    p.set_defaults(func=cmd_sweep)
