"""What the commands print (the per-joint and the comparison tables) and where they write: `output_dir`, the
one policy for a command's folder (never overwritten silently, held while written)."""

from __future__ import annotations

import contextlib
import itertools
from pathlib import Path

from ppc_gym.atomic import InUse, check_writable, claim, is_leftover
from ppc_gym.results import outcome


def table(results: dict) -> str:
    """The per-joint table printed after a run."""
    head = f"{'joint':>6} {'w1':>7} {'RMSTE':>8} {'max|e|':>8} {'max|e|/w1':>10} {'t out(s)':>8} {'sat':>6}"
    lines = [
        f"{results['task']} / {results['controller']} / payload {results['payload_kg']:g} kg / "
        f"t_u {results['t_u']} s / seed {results['seed']}",
        head,
    ]
    for j, name in enumerate(results["joints"]):
        lines.append(
            f"{name:>6} {results['w1'][j]:7.4f} {results['rmste'][j]:8.4f} {results['max_abs_error'][j]:8.4f} "
            f"{results['max_error_ratio'][j]:10.3f} {results['time_outside_bounds_s'][j]:8.3f} "
            f"{results['saturation_fraction'][j]:6.3f}"
        )
    status = {"halted": "HALTED (safety)", "incomplete": "incomplete"}.get(outcome(results), "completed")
    clearance = results["min_clearance_m"]
    lines.append(
        f"{status}; collision: {results['collision']}; "
        f"min clearance: {'n/a' if clearance is None else f'{clearance:.4f} m'}; "
        f"inside bounds: {max(results['max_error_ratio']) < 1}; outcome: {outcome(results)}"
    )
    return "\n".join(lines)


# What each command leaves at the top of its folder: run (results.json), compare and sweep (summary.csv),
# train-rl (summary.json), compare-tuners (leaderboard.csv); an interrupted compare leaves run folders only.
OUTPUT_MARKS = ("results.json", "summary.csv", "summary.json", "leaderboard.csv")


def holds_results(folder: Path) -> bool:
    """Whether a ppc-gym command wrote `folder` (so that --overwrite may replace it whole)."""
    if any((folder / name).is_file() for name in OUTPUT_MARKS):
        return True
    return any((child / "results.json").is_file() for child in folder.iterdir() if child.is_dir())


@contextlib.contextmanager
def output_dir(args, default: Path):
    """Where a command writes, held for the block (`atomic.claim`: a second command on the same folder
    refuses at once, naming this process). Earlier results are never overwritten silently: a default
    folder that already holds results gets a numbered sibling (runs/x_2, ...; one that another command
    holds is skipped), an explicit --out needs --overwrite. A folder no ppc-gym command wrote is never
    replaced, --overwrite or not (it would be deleted whole). The checks run under the lock, so that
    a command finishing meanwhile cannot have its results replaced unasked."""
    out = check_writable(Path(args.out) if args.out else default)
    with claim(out):
        if _may_write(args, out):
            yield out
            return
    for k in itertools.count(2):
        sibling = out.parent / f"{out.name}_{k}"
        if sibling.exists():
            continue
        with contextlib.ExitStack() as stack:
            try:
                stack.enter_context(claim(sibling))
            except InUse:
                continue
            if sibling.exists():  # finished by another command meanwhile
                continue
            yield sibling
            return


def _may_write(args, out: Path) -> bool:
    """Whether `out` itself may take the results (False: a default folder holding results, so a
    numbered sibling); an explicit --out that may not is an error."""
    if not out.exists() or all(is_leftover(p) for p in out.iterdir()):
        return True  # leftovers of an interrupted write are no results
    ours = holds_results(out)
    if args.overwrite and ours:
        return True
    if args.out and not ours:
        raise ValueError(
            f"--out {str(out)!r} holds files no ppc-gym command wrote (no {', '.join(OUTPUT_MARKS)} or run "
            "folders): give a new or empty folder; --overwrite replaces earlier results only"
        )
    if args.out:
        raise ValueError(f"{out} already holds results; pass --overwrite to replace them, or another --out")
    return False


def check_out_file(path: str | Path) -> Path:
    """An --out that names a file (oracle's JSON): not a folder, and in a folder that can be written."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"--out must be a file, got {str(path)!r}, which is an existing folder")
    check_writable(path.parent, what=f"--out {str(path)!r}: its folder")
    return path


def compare_table(rows: list[dict]) -> str:
    joints = rows[0]["joints"]
    head = f"{'controller':>22} {'kg':>4} " + " ".join(f"{j:>7}" for j in joints) + "  worst|e|/w1  sat  coll  status"
    lines = ["RMSTE (rad) per joint", head]
    for r in rows:
        lines.append(
            f"{r['controller']:>22} {r['payload_kg']:4g} "
            + " ".join(f"{v:7.4f}" for v in r["rmste"])
            + f"  {max(r['max_error_ratio']):11.3f} {max(r['saturation_fraction']):4.2f}"
            + f"  {'yes' if r['collision'] else 'no':>4}  {outcome(r)}"
        )
    return "\n".join(lines)
