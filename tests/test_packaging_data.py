"""An installed ppc_gym outside the checkout: its data come from the package whatever folder it runs
from, and what is not installed (the teaching notebooks) is said, not silently skipped."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """ppc_gym installed from the checkout into a folder of its own (no dependencies)."""
    target = tmp_path_factory.mktemp("site")
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(ROOT)],
        check=True,
        capture_output=True,
    )
    return target


def _python(site: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(site), "PATH": os.environ.get("PATH", "/usr/bin:/bin"), "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, env=env)


def test_a_shipped_env_ignores_a_same_named_file_in_the_working_folder(site, tmp_path):
    (tmp_path / "free_space.xml").write_text("<mujoco><worldbody/></mujoco>")  # the user's own file
    (tmp_path / "gain_sets").mkdir()
    (tmp_path / "gain_sets" / "ppc_paper_case1.yaml").write_text("controller: pid\n")
    (tmp_path / "my_arm.xml").write_text("<mujoco/>")
    code = (
        "import gymnasium as gym, ppc_gym\n"
        "from ppc_gym.data import data_file\n"
        "from ppc_gym.control.gain_sets import load_gain_set\n"
        "env = gym.make('BaxterFreeSinePPC-v0'); env.reset(seed=0)\n"
        "print(env.unwrapped.plant.n, load_gain_set('ppc_paper_case1').controller)\n"
        "print(data_file('assets', 'free_space.xml'))\n"
        "print(data_file('assets', 'my_arm.xml'))\n"  # a file the package does not ship: the user's
    )
    out = _python(site, tmp_path, "-c", code)
    assert out.returncode == 0, out.stderr
    counts, shipped, own = out.stdout.split("\n")[:3]
    assert counts.split() == ["7", "ppc"]
    assert Path(shipped).parent == site / "ppc_gym" / "_data" / "assets"
    assert own == "my_arm.xml"


def test_executing_the_labs_from_an_installed_package_says_where_the_notebooks_are(site, tmp_path):
    out = _python(site, tmp_path, "-m", "ppc_gym.labs", "--execute")
    assert out.returncode == 2  # argparse's usage error, not a silent success that ran nothing
    assert "no notebooks in" in out.stderr and "notebooks/ folder of a checkout" in out.stderr
