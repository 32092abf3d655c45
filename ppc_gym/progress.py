"""Progress bars on stderr, one rule for every command: shown only where stderr is a terminal (quiet in
pipes and logs), and never under `ppc-gym --quiet`."""

from __future__ import annotations

import sys

QUIET = [False]  # set by the CLI's --quiet


def shown() -> bool:
    """Whether a bar would show: stderr is a terminal and --quiet was not given."""
    return not QUIET[0] and sys.stderr.isatty()


def bar(iterable=None, **kwargs):
    """A tqdm bar (`leave=False` unless given) under the rule above."""
    from tqdm import tqdm

    kwargs.setdefault("leave", False)
    return tqdm(iterable, disable=not shown(), **kwargs)
