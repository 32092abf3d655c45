"""Trials per minute of an Optuna study on PostgreSQL with 1 and 2 worker processes (`python -m
ppc_gym.bench_tuning [--trials N]`). Each worker is a `ppc-gym tune-worker` process, as on other
machines; the server is a throwaway one on loopback. Pruning is off so that every trial costs the same
(both payloads of tuning/search/ppc_default.yaml). The aim on a 2-core machine: 2 workers >= 1.8x, which
only an otherwise idle machine can show: the load average is printed before and after."""

from __future__ import annotations

import argparse
import os
import statistics
import time

from ppc_gym.tasks import load_task
from ppc_gym.tuning.local_postgres import throwaway_server
from ppc_gym.tuning.optuna_tuner import load_search_space, open_study, run_workers


def trials_per_minute(url: str, workers: int, trials: int, name: str) -> tuple[float, float]:
    """(steady trials/min: trials after each worker's first, which pays for imports and compiling, over
    the time from the last such first trial's end to the last trial's end; trials/min over the wall clock
    including the workers' start-up)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study, objective, _ = open_study(
        load_task("case1"),
        load_search_space("ppc_default"),
        n_trials=trials,
        storage=url,
        study_name=name,
        worker="main",
        prune=False,
        heartbeat_s=5,
    )
    start = time.perf_counter()
    run_workers(workers, study, objective, url, heartbeat_s=5)
    wall = time.perf_counter() - start
    done = sorted(
        (t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"), key=lambda t: t.datetime_complete
    )
    firsts = {}
    for t in done:
        firsts.setdefault(t.user_attrs["worker"], t)
    warm = max(t.datetime_complete for t in firsts.values())
    steady = [t for t in done if t.datetime_complete > warm]
    window = (steady[-1].datetime_complete - warm).total_seconds()
    return 60 * len(steady) / window, 60 * len(done) / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=48, help="trials per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="measurements of each worker count")
    args = parser.parse_args()
    print(f"{os.cpu_count()} cores, load average before: {os.getloadavg()[0]:.2f}")
    ratios, rates = [], {1: [], 2: []}
    with throwaway_server() as url:
        for repeat in range(args.repeats):  # interleaved, so that a change in the machine's load hits both
            for n in (1, 2):
                rates[n].append(trials_per_minute(url, n, args.trials, f"bench_{n}_{repeat}"))
            ratios.append(rates[2][-1][0] / rates[1][-1][0])
            print(
                f"repeat {repeat}: 1 worker {rates[1][-1][0]:.1f}, 2 workers {rates[2][-1][0]:.1f} trials/min "
                f"(steady; {rates[1][-1][1]:.1f} and {rates[2][-1][1]:.1f} over the wall clock): {ratios[-1]:.2f}x",
                flush=True,
            )
    print(
        f"2 workers / 1 worker, median of {len(ratios)}: {statistics.median(ratios):.2f}x (aim >= 1.8x); "
        f"load average after: {os.getloadavg()[0]:.2f}"
    )


if __name__ == "__main__":
    main()
