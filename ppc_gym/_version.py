"""The package's version, from its installed metadata (the one place it is written is pyproject.toml); a
module of its own, so that the modules that record it (results, planning caches) need not import the
package's __init__, which registers the envs."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ppc_gym")
except PackageNotFoundError:  # a source tree on sys.path without an installed distribution
    __version__ = "0+unknown"
