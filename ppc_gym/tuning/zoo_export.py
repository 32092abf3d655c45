"""`python -m ppc_gym.tuning.zoo_export FOLDER [NAME ...]`: the shipped RL policies in rl-zoo3's folder layout
(docs/rl.md, "Running a shipped policy"), for `python -m rl_zoo3.enjoy --gym-packages ppc_gym -f FOLDER ...`."""

from __future__ import annotations

import argparse


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m ppc_gym.tuning.zoo_export", description=__doc__)
    parser.add_argument("folder", help="rl-zoo3's log folder (its -f / --folder)")
    parser.add_argument("names", nargs="*", help="NAME or NAME_seedK of shipped policies (default: all)")
    args = parser.parse_args(argv)
    from ppc_gym.tuning.rl import export_rl_zoo3

    try:
        runs = export_rl_zoo3(args.folder, args.names or None)
    except ValueError as exc:
        parser.error(str(exc))
    for run in runs:
        print(run)


if __name__ == "__main__":
    main()
