"""Reading YAML settings files: by path, or by name among those shipped in tuning/ (their models are
in ppc_gym.settings and beside the code each one configures)."""

from __future__ import annotations

from pathlib import Path

import yaml

from ppc_gym.data import data_dir, data_file
from ppc_gym.settings import SettingsError


def shipped_yaml(subdir: str, name_or_path: str | Path, what: str) -> tuple[Path, dict]:
    """(path, mapping) of a YAML file given by path, or by name in tuning/SUBDIR/ (`what` names it in errors)."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        if not path.exists():
            raise FileNotFoundError(f"{what} file {path} does not exist")
    else:
        shipped = sorted(p.stem for p in (data_dir("tuning") / subdir).glob("*.yaml"))
        if str(name_or_path) not in shipped:
            raise FileNotFoundError(f"{what} {name_or_path!s} is neither a YAML file nor one of {shipped}")
        path = data_file("tuning", Path(subdir) / f"{name_or_path}.yaml")
    raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise SettingsError(str(path), None, f"a mapping of keys to values (a {what} file)", raw)
    return path, raw


def read_yaml(path: Path):
    """The YAML document in path; a syntax error is a one-line ValueError naming file, line and column."""
    try:
        return yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ValueError(f"{path}: not valid YAML ({where}{problem})") from None
