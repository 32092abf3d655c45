"""The wheel carries the data folders: an installed ppc_gym finds assets/, envs/ and tuning/ without
a checkout."""

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).parents[1]


def test_wheel_holds_every_data_file(tmp_path):
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(ROOT)],
        check=True,
        capture_output=True,
    )
    wheel = next(tmp_path.glob("ppc_gym-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for folder in ("assets", "envs", "tuning"):
        files = [p for p in (ROOT / folder).rglob("*") if p.is_file()]
        assert files
        for p in files:
            assert f"ppc_gym/_data/{p.relative_to(ROOT).as_posix()}" in names, p


def test_installed_package_reads_its_data_outside_the_checkout(tmp_path):
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(tmp_path / "site"), str(ROOT)],
        check=True,
        capture_output=True,
    )
    code = (
        "import ppc_gym, ppc_gym.data as d; from ppc_gym.tasks import load_task; "
        "assert '_data' in str(d.data_dir('assets')), d.data_dir('assets'); "
        "t = load_task('case1'); print(t.id, len(t.w1()))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(tmp_path / "site"), "PATH": "/usr/bin:/bin", "MUJOCO_GL": "egl"},
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[:2] == ["BaxterFreeSinePPC-v0", "7"]


def test_version_comes_from_the_package_metadata():
    import tomllib
    from importlib.metadata import version

    import ppc_gym

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert ppc_gym.__version__ == version("ppc_gym") == declared


def test_the_labs_extra_installs_what_the_labs_page_runs():
    """`pip install -e ".[labs]"` brings JupyterLab (`jupyter lab notebooks/`), nbconvert, the kernel, lab 4's
    sliders and what `python -m ppc_gym.labs --execute` needs; notebooks/README.md says so."""
    import re
    import tomllib

    labs = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]["labs"]
    names = {re.match(r"[A-Za-z0-9_.-]+", r).group(0).lower() for r in labs}
    assert {"jupyterlab", "nbconvert", "ipykernel", "ipywidgets", "nbclient", "nbformat"} <= names
    assert 'pip install -e ".[labs]"' in (ROOT / "notebooks" / "README.md").read_text()
