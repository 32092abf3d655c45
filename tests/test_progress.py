"""Progress bars: one rule for every command (issue 26, item 5)."""

import io

from ppc_gym import progress
from ppc_gym.cli import build_parser


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_bars_show_on_a_terminal_only_and_never_under_quiet(monkeypatch):
    monkeypatch.setattr(progress, "QUIET", [False])
    terminal = _Terminal()
    monkeypatch.setattr("sys.stderr", terminal)
    with progress.bar(total=3, desc="shown", file=terminal) as bar:
        bar.update(3)
    assert "shown" in terminal.getvalue() and progress.shown()
    monkeypatch.setattr(progress, "QUIET", [True])
    quiet = _Terminal()
    monkeypatch.setattr("sys.stderr", quiet)
    with progress.bar(total=3, desc="hidden", file=quiet) as bar:
        bar.update(3)
    assert quiet.getvalue() == "" and not progress.shown()
    monkeypatch.setattr(progress, "QUIET", [False])
    pipe = io.StringIO()  # not a terminal
    monkeypatch.setattr("sys.stderr", pipe)
    with progress.bar(total=3, desc="piped", file=pipe) as bar:
        bar.update(3)
    assert pipe.getvalue() == ""
    monkeypatch.setenv("PPC_GYM_PROGRESS", "1")  # a log that wants them
    with progress.bar(total=3, desc="logged", file=pipe) as bar:
        bar.update(3)
    assert "logged" in pipe.getvalue()


def test_quiet_is_a_flag_of_every_command():
    parser = build_parser()
    assert parser.parse_args(["--quiet", "compare-tuners", "case1"]).quiet
    assert parser.parse_args(["-q", "run", "case1"]).quiet
    assert not parser.parse_args(["run", "case1"]).quiet
