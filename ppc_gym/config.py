"""Reading settings: named YAML files shipped in tuning/, and settings dataclasses from dicts."""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import yaml

from ppc_gym.data import data_dir, data_file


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
        raise ValueError(f"{path}: expected a mapping of keys to values")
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


def settings_from_dict(cls, raw: dict | None, what: str):
    """A settings dataclass from a mapping; an unknown key is an error that lists the known ones."""
    if raw is not None and not isinstance(raw, dict):
        raise ValueError(f"{what} settings must be a mapping of setting to value, got {raw!r}")
    raw = dict(raw or {})
    known = sorted(f.name for f in fields(cls))
    unknown = sorted(set(raw) - set(known))
    if unknown:
        raise ValueError(f"unknown {what} setting(s) {unknown}; known: {known}")
    for f in fields(cls):
        if f.name in raw:
            _check_setting(raw[f.name], str(f.type), f"{what} setting {f.name!r}")
    return cls(**raw)


def _check_setting(value, kind: str, name: str) -> None:
    """A number setting is a finite real (YAML's true or .nan is none); a switch is a boolean."""
    from ppc_gym.checks import flag, number

    optional = kind.endswith("| None")
    kind = kind.removesuffix("| None").strip()
    if value is None and optional:
        return
    if kind in ("float", "int"):
        x = number(value, name)
        if kind == "int" and x != int(x):
            raise ValueError(f"{name} must be a whole number, got {value!r}")
    elif kind == "bool":
        flag(value, name)
    elif kind == "str" and not isinstance(value, str):
        raise ValueError(f"{name} must be a string, got {value!r}")
