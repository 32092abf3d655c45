"""Progress bars on stderr, one rule for every command: shown only where stderr is a terminal (quiet in
pipes and logs) or where the environment sets PPC_GYM_PROGRESS=1 (a log that wants them), and never under
`ppc-gym --quiet`."""

from __future__ import annotations

import os
import sys

QUIET = [False]  # set by the CLI's --quiet


def shown() -> bool:
    """Whether a bar would show: --quiet was not given, and stderr is a terminal or PPC_GYM_PROGRESS=1."""
    return not QUIET[0] and (os.environ.get("PPC_GYM_PROGRESS") == "1" or sys.stderr.isatty())


def bar(iterable=None, **kwargs):
    """A tqdm bar (`leave=False` unless given) under the rule above."""
    from tqdm import tqdm

    kwargs.setdefault("leave", False)
    return tqdm(iterable, disable=not shown(), **kwargs)
