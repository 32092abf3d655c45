"""Trials per minute of an Optuna study on PostgreSQL with 1 and 2 worker processes (`python -m
ppc_gym.bench_tuning [--trials N]`). Each worker is a `ppc-gym tune-worker` process, as on other
machines; the server is a throwaway one on loopback. Pruning is off so that every trial costs the same
(both payloads of tuning/search/ppc_default.yaml). The aim on a 2-core machine: 2 workers >= 1.8x."""
from __future__ import annotations

import argparse
import os
import time

from ppc_gym.tasks import load_task
from ppc_gym.tuning.local_postgres import throwaway_server
from ppc_gym.tuning.optuna_tuner import load_search_space, open_study, run_workers


def trials_per_minute(url: str, workers: int, trials: int) -> tuple[float, float]:
    """(trials/min from the first trial's start to the last one's end, trials/min over the wall clock
    including the workers' start-up)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study, objective, _ = open_study(load_task("case1"), load_search_space("ppc_default"), n_trials=trials,
                                     storage=url, study_name=f"bench_{workers}", worker="main", prune=False,
                                     heartbeat_s=5)
    start = time.perf_counter()
    run_workers(workers, study, objective, url, heartbeat_s=5)
    wall = time.perf_counter() - start
    done = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    window = (max(t.datetime_complete for t in done) - min(t.datetime_start for t in done)).total_seconds()
    return 60 * len(done) / window, 60 * len(done) / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=24, help="trials per measurement")
    args = parser.parse_args()
    print(f"{os.cpu_count()} cores, load average before: {os.getloadavg()[0]:.2f}")
    with throwaway_server() as url:
        rates = {n: trials_per_minute(url, n, args.trials) for n in (1, 2)}
    for n, (steady, wall) in rates.items():
        print(f"{n} worker(s): {steady:6.1f} trials/min while trials ran, {wall:6.1f} over the wall clock")
    print(f"2 workers / 1 worker: {rates[2][0] / rates[1][0]:.2f}x while trials ran "
          f"({rates[2][1] / rates[1][1]:.2f}x over the wall clock); aim >= 1.8x")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
