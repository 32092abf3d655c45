"""The flags' types and the flags several commands share: each type checks its text before any work, and
a usage error is one line."""

from __future__ import annotations

import argparse
import math

from ppc_gym.checks import DQ_NOISE_MAX, Q_NOISE_MAX
from ppc_gym.plant.sim import MAX_COMMAND_DELAY, PlantOptions
from ppc_gym.tuning.tune_study import check_storage_url


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the usage text is one --help away)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _finite(text: str) -> float:
    """A float flag: NaN and inf are usage errors (they would reach the plant and the results)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _at_least(low: float, strict: bool = False, high: float | None = None):
    """A finite-number flag >= low (> low when strict; <= high when given): noise levels, budgets, times."""
    accepted = f"a finite number {'>' if strict else '>='} {low:g}" + (f" and <= {high:g}" if high is not None else "")

    def check(text: str) -> float:
        try:
            value = _finite(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}") from None
        if value < low or (strict and value == low) or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}")
        return value

    return check


def _whole(low: int):
    """A whole-number flag >= low: counts (trials, workers, points, timesteps), seconds, seeds."""
    accepted = f"a whole number >= {low}"

    def check(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}")
        return value

    return check


_seed = _whole(0)  # NumPy's generators take no negative seed


def _seeds(text: str) -> list[int]:
    """Comma-separated distinct seeds, each a whole number >= 0 (one run folder per seed)."""
    accepted = "comma-separated distinct whole numbers >= 0"
    try:
        values = [_seed(v.strip()) for v in text.split(",") if v.strip()]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}") from None
    if not values or len(set(values)) < len(values):
        raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}")
    return values


def _floats(text: str) -> list[float]:
    """Comma-separated distinct finite numbers (payloads: each names one run folder)."""
    accepted = "comma-separated distinct finite numbers"
    try:
        values = [_finite(v) for v in text.split(",") if v.strip()]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}") from None
    if not values or len(set(values)) < len(values):
        raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}")
    return values


def _storage_url(text: str) -> str:
    """An Optuna storage (journal:PATH or a database URL), checked before any trial
    (`tune_study.check_storage_url`)."""
    try:
        return check_storage_url(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _names_from(choices):
    """Comma-separated names, each one of `choices`."""
    accepted = f"comma-separated distinct names from {','.join(choices)}"

    def check(text: str) -> list[str]:
        try:
            names = _names(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}") from None
        if not set(names) <= set(choices):
            raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}")
        return names

    return check


def _nonempty(text: str) -> str:
    """A name or path flag: an empty one would silently mean the default."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a non-empty name or path, got {text!r}")
    return text


def _names(text: str) -> list[str]:
    """Comma-separated distinct names (controllers, tuners: each names one run folder)."""
    names = [v.strip() for v in text.split(",") if v.strip()]
    if not names or len(set(names)) < len(names):
        raise argparse.ArgumentTypeError(f"expected comma-separated distinct names, got {text!r}")
    return names


def _delay_steps(text: str) -> int:
    if not text.isdigit() or int(text) > MAX_COMMAND_DELAY:
        raise argparse.ArgumentTypeError(
            f"expected a whole number of control periods 0-{MAX_COMMAND_DELAY}, given {text!r}"
        )
    return int(text)


def plant_options(args):
    """PlantOptions from the --command-delay / --q-noise / --dq-noise flags (None: the ideal plant); the
    flags' parsers have checked the noise levels (finite, >= 0), and PlantOptions checks them again."""
    if not (args.command_delay or args.q_noise or args.dq_noise):
        return None
    return PlantOptions(command_delay=args.command_delay, q_noise_std=args.q_noise, dq_noise_std=args.dq_noise)


def _add_common_flags(
    p, out_help: str, plant: bool = True, seed_help: str | None = None, overwrite: bool = True
) -> None:
    """--seed, --out, --overwrite (unless the command resumes what --out holds), and the plant's fidelity flags."""
    p.add_argument("--seed", type=_seed, default=0, help=seed_help)
    p.add_argument("--out", type=_nonempty, help=out_help)
    if overwrite:
        p.add_argument("--overwrite", action="store_true", help="replace the results already in --out")
    if plant:
        _add_delay_flag(p)
        p.add_argument(
            "--q-noise", type=_at_least(0, high=Q_NOISE_MAX), default=0.0, help="encoder position noise, rad (std)"
        )
        p.add_argument(
            "--dq-noise", type=_at_least(0, high=DQ_NOISE_MAX), default=0.0, help="encoder velocity noise, rad/s (std)"
        )


def _add_delay_flag(p) -> None:
    p.add_argument(
        "--command-delay",
        nargs="?",
        const=1,
        default=0,
        type=_delay_steps,
        metavar="STEPS",
        help="apply each torque STEPS control periods late (1 ms each at Baxter's rate; the flag alone: 1)",
    )
