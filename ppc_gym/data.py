"""Where the data folders (assets/, envs/, tuning/) are, in a wheel or in a checkout."""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
_FOLDERS = ("assets", "envs", "tuning")


def data_dir(name: str) -> Path:
    """Folder `name` (assets, envs or tuning): ppc_gym/_data/NAME in a wheel, else the checkout's."""
    if name not in _FOLDERS:
        raise ValueError(f"unknown data folder {name!r}; expected one of {_FOLDERS}")
    for base in (_PACKAGE / "_data", _PACKAGE.parent):
        if (base / name).is_dir():
            return base / name
    raise FileNotFoundError(f"data folder {name!r} not found under {_PACKAGE / '_data'} or {_PACKAGE.parent}")


def data_file(name: str, relative: str | Path) -> Path:
    """A file inside data folder `name`, else the path as given (absolute, or from the working
    directory). The shipped file comes first: a task file's `model: shelf.xml` must not pick up a
    shelf.xml that happens to lie in the folder the user runs from."""
    path = Path(relative)
    if path.is_absolute():
        return path
    shipped = data_dir(name) / path
    if shipped.exists():
        return shipped
    if path.exists():
        return path
    raise FileNotFoundError(f"{relative!s} not found in {data_dir(name)} nor in the working directory")
