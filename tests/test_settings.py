"""The one settings layer (ppc_gym.settings): every kind of file fails the same way, naming the file,
the key, what was expected and what was given; unknown keys are errors; each controller declares its
gains; a task resolves into a new object; results.json stores the run's outcome."""

import json
import math
import re
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import ppc_gym  # noqa: F401  (registers the envs)
from ppc_gym.control import CONTROLLERS, controller_class
from ppc_gym.control.gain_sets import build_controller, list_gain_sets, load_gain_set
from ppc_gym.data import data_file
from ppc_gym.experiment import resolve_gains, run
from ppc_gym.planning.settings import BoundsSettings, PlannerSettings
from ppc_gym.results import outcome, read_run, write_run
from ppc_gym.tasks import ResolvedTask, load_task
from ppc_gym.tuning.optuna_tuner import load_search_space
from ppc_gym.tuning.rl import load_rl_config

ONE_LINE = r"^{file}: key '{key}'( entry \S+)?: expected .+, given .+$"


def _file(tmp_path, name: str, body: dict) -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(body))
    return path


def _shipped(folder: str, name: str) -> dict:
    return yaml.safe_load(data_file(folder, name).read_text())


def _error(load, path) -> str:
    with pytest.raises(ValueError) as info:
        load(path)
    message = str(info.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize(
    "kind, key, value, given",
    [
        ("task", "duration_s", float("nan"), "nan"),
        ("task", "planner", {"time_limit_s": -1.0}, "-1.0"),
        ("gains", "t_u", True, "True"),
        ("space", "violation_penalty", "high", "'high'"),
        ("rl", "ppc_gym", {"seeds": [0.5]}, "0.5"),
    ],
)
def test_every_kind_of_file_fails_in_one_line_naming_file_key_expected_and_given(tmp_path, kind, key, value, given):
    body, load = {
        "task": (lambda: _shipped("envs", "BaxterShelfPPC-v0.yaml"), load_task),
        "gains": (lambda: _shipped("tuning", "gain_sets/ppc_paper_case1.yaml"), load_gain_set),
        "space": (lambda: _shipped("tuning", "search/ppc_default.yaml"), load_search_space),
        "rl": (lambda: _shipped("tuning", "rl/ppo_lag_case1.yaml"), load_rl_config),
    }[kind]
    body = {**body(), key: value}
    path = _file(tmp_path, f"{kind}.yaml", body)
    nested = {"planner": "planner.time_limit_s", "ppc_gym": "ppc_gym.seeds"}.get(key, key)
    message = _error(load, path)
    assert re.match(ONE_LINE.format(file=re.escape(str(path)), key=re.escape(nested)), message), message
    assert message.endswith(f", given {given}")


@pytest.mark.parametrize("kind", ["task", "gains", "space"])
def test_unknown_keys_are_refused_with_the_known_ones(tmp_path, kind):
    body, load = {
        "task": (_shipped("envs", "BaxterFreeSinePPC-v0.yaml"), load_task),
        "gains": (_shipped("tuning", "gain_sets/pid_paper.yaml"), load_gain_set),
        "space": (_shipped("tuning", "search/ppc_shelf.yaml"), load_search_space),
    }[kind]
    path = _file(tmp_path, f"{kind}.yaml", {**body, "colour": "blue"})
    message = _error(load, path)
    assert message.startswith(f"{path}: unknown key 'colour'; known: [")
    assert all(repr(key) in message for key in body)  # the file's own keys are among the known ones


def test_a_missing_violation_penalty_names_the_file_and_the_key(tmp_path):
    body = _shipped("tuning", "search/ppc_default.yaml")
    del body["violation_penalty"]
    path = _file(tmp_path, "space.yaml", body)
    assert _error(load_search_space, path) == f"{path}: missing key 'violation_penalty'"


def test_settings_blocks_are_typed_models():
    assert PlannerSettings.from_dict({"algorithm": "RRTConnect"}).algorithm == "RRTConnect"  # any case
    with pytest.raises(
        ValueError,
        match=r"^planner: key 'algorithm': expected one of \['rrt', 'rrtconnect', "
        r"'rrtstar'\], given 'prm'$",
    ):
        PlannerSettings.from_dict({"algorithm": "prm"}, "planner")
    with pytest.raises(ValueError, match=r"^bounds: key 'samples': expected a whole number, given 2.5$"):
        BoundsSettings.from_dict({"samples": 2.5}, "bounds")
    with pytest.raises(ValueError, match=r"^bounds: key 'certify_shrink': expected true or false, given 'yes'$"):
        BoundsSettings.from_dict({"certify_shrink": "yes"}, "bounds")


def test_each_controller_declares_its_gains_and_every_shipped_set_builds():
    for name, cls in CONTROLLERS.items():
        assert cls.name == name and cls.Gains.model_fields["controller"].annotation.__args__ == (name,)
    with pytest.raises(ValueError, match=r"unknown controller 'lqr'; expected one of \['funnel', 'pid', 'ppc'\]"):
        controller_class("lqr")
    w1 = np.full(7, 0.05)
    for name in list_gain_sets():
        gains = load_gain_set(name)
        controller = build_controller(gains, 7, w1, 1e-3, effort_limit=np.full(7, 50.0))
        assert isinstance(controller, CONTROLLERS[gains.controller]) and controller.n == 7


def test_a_task_resolves_into_a_new_object_and_stays_as_declared():
    case1 = load_task("case1")
    resolved = case1.resolve(1e-3)
    assert isinstance(resolved, ResolvedTask) and resolved.duration_s == case1.duration_s == 10.0
    assert case1.resolve(1e-3) is resolved and case1.reference(1e-3) is resolved.reference
    shorter = replace(case1, duration_s=2.0)  # a changed task resolves again, not from the old one
    assert shorter.resolve(1e-3).reference.duration == pytest.approx(2.0)
    shelf = load_task("case2")  # duration_s 'auto': planned (from the cache), the task itself unchanged
    assert shelf.resolve().duration_s == pytest.approx(shelf.resolve().reference.duration) and shelf.duration_s is None


def test_outcome_is_stored_in_results_json_and_computed_for_older_files(tmp_path):
    task = replace(load_task("case1"), duration_s=0.3)
    results, trace = run(task, resolve_gains(task, "pid"))
    write_run(tmp_path / "new", results, trace.arrays())
    stored = json.loads((tmp_path / "new" / "results.json").read_text())
    old = {k: v for k, v in stored.items() if k != "outcome"}
    assert stored["outcome"] == outcome(old) == outcome(read_run(tmp_path / "new")[0])
    assert outcome({**old, "halted": True}) == "halted"


def test_the_payload_limit_is_the_tasks_not_baxters():
    assert load_task("case1").max_payload_kg == 2.2
    with pytest.raises(ValueError, match=r"payload mass \(kg, the task's max_payload_kg is 2.2\) must be .*got 2.5"):
        run(load_task("case1"), resolve_gains(load_task("case1"), "pid"), payload_kg=2.5)
    t = np.linspace(0.0, 0.2, 5)
    q_d = np.tile(np.array([0.0, -0.5, 0.0, 1.0, 0.0, 0.5, 0.0]), (t.size, 1))
    baxter_xml = str(data_file("assets", "free_space.xml"))
    env = gym.make("PPCTracking-v0", model_xml=baxter_xml, reference={"t": t, "q_d": q_d}, w1=0.1, payload_kg=3.0)
    assert env.unwrapped.task.max_payload_kg == math.inf  # the generic env applies no rated payload
    env.reset(seed=0)
    assert env.unwrapped.plant.payload_kg == 3.0
    arm = str(Path(__file__).parent / "assets" / "three_link_arm.xml")  # no payload body: it carries none
    with pytest.raises(ValueError, match=r"payload_kg .* must be a finite number in \[0, 0\], got 0.5"):
        gym.make("PPCTracking-v0", model_xml=arm, reference={"t": t, "q_d": q_d[:, :3]}, w1=0.1, payload_kg=0.5)


def test_every_file_of_envs_is_checked_the_generic_envs_too(tmp_path):
    from ppc_gym.tasks import GenericEnvFile, Task, env_file, task_files

    kinds = {name: type(env_file(path)) for name, path in task_files().items()}
    assert kinds.pop("PPCTracking-v0") is GenericEnvFile and set(kinds.values()) == {Task}
    body = _shipped("envs", "PPCTracking-v0.yaml")
    path = _file(tmp_path, "generic.yaml", {**body, "kwarg": {"decision": "step"}})
    assert _error(env_file, path) == f"{path}: unknown key 'kwarg'; known: ['description', 'generic', 'id', 'kwargs']"


# ----- the one YAML loader (ppc_gym.config.Loader): what PyYAML alone would get wrong ---------------
FILES = {
    "task": (("envs", "BaxterShelfPPC-v0.yaml"), load_task),
    "gains": (("tuning", "gain_sets/ppc_paper_case1.yaml"), load_gain_set),
    "space": (("tuning", "search/ppc_default.yaml"), load_search_space),
    "rl": (("tuning", "rl/ppo_lag_case1.yaml"), load_rl_config),
}


@pytest.mark.parametrize("kind", sorted(FILES))
def test_a_key_given_twice_is_an_error_naming_the_file_and_the_key(tmp_path, kind):
    """PyYAML keeps the last of two equal keys silently; every file the project reads refuses them."""
    (folder, name), load = FILES[kind]
    text = data_file(folder, name).read_text()
    first = next(line for line in text.splitlines() if re.match(r"^\w+:", line))  # e.g. "id: BaxterShelfPPC-v0"
    path = tmp_path / f"{kind}.yaml"
    path.write_text(text + "\n" + first + "\n")
    message = _error(load, path)
    key = first.split(":")[0]
    assert message.startswith(f"{path}: ") and f"key {key!r} is given twice" in message, message


def test_a_key_given_twice_in_a_nested_mapping_is_an_error_too(tmp_path):
    text = data_file("envs", "BaxterShelfPPC-v0.yaml").read_text().replace("planner:\n", "planner:\n  margin: 0.5\n", 1)
    path = tmp_path / "task.yaml"
    path.write_text(text)
    assert "key 'margin' is given twice" in _error(load_task, path)


def test_numbers_such_as_1e12_are_floats_as_a_user_means_them(tmp_path):
    """YAML 1.1 (PyYAML) reads 1e12 and 1E-3 as strings (it wants 1.0e+12); the project's loader reads floats."""
    from ppc_gym.config import load_yaml

    got = load_yaml("a: 1e12\nb: 1E-3\nc: -2e+3\nd: 1.5\ne: 12\nf: e12\ng: 1e\nh: .inf\ni: 1_000\n")
    assert got == {"a": 1e12, "b": 1e-3, "c": -2e3, "d": 1.5, "e": 12, "f": "e12", "g": "1e", "h": math.inf, "i": 1000}
    assert all(type(got[k]) is float for k in "abcdh") and type(got["e"]) is int
    body = data_file("tuning", "gain_sets/ppc_paper_case1.yaml").read_text()
    path = tmp_path / "gains.yaml"
    path.write_text(re.sub(r"(?m)^t_u: .*$", "t_u: 1e-1", body))
    assert load_gain_set(path).values["t_u"] == 0.1


def test_a_file_that_is_not_utf8_text_names_the_file(tmp_path):
    path = tmp_path / "gains.yaml"
    path.write_bytes(b"controller: ppc\n\xff\xfe\x00\x01binary\n")
    message = _error(load_gain_set, path)
    assert message.startswith(f"{path}: not a UTF-8 text file"), message
