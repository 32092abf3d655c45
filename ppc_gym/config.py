"""Reading YAML settings files: by path, or by name among those shipped in tuning/ (their models are
in ppc_gym.settings and beside the code each one configures)."""

from __future__ import annotations

from pathlib import Path

import re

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


class Loader(yaml.SafeLoader):
    """The project's one YAML loader: PyYAML's safe loader, with two changes. A key given twice in a
    mapping is an error (PyYAML keeps the last one silently), and numbers such as 1e12 or 1E-3 are
    floats (YAML 1.1, which PyYAML follows, wants a dot and a signed exponent: '1e12' is a string)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                except TypeError:  # an unhashable key: PyYAML's own error says so
                    break
                if duplicate:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"key {key!r} is given twice", key_node.start_mark
                    )
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def load_yaml(text: str):
    """The YAML document in text, read by the project's Loader."""
    return yaml.load(text, Loader=Loader)  # noqa: S506 - Loader is a SafeLoader


def read_yaml(path: Path):
    """The YAML document in path; a syntax error, a key given twice or a file that is not UTF-8 text
    is a one-line ValueError naming the file (and line and column)."""
    try:
        return load_yaml(Path(path).read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ValueError(f"{path}: not valid YAML ({where}{problem})") from None
