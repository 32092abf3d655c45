"""Gain sets are data: shipped sets load, user files work, malformed files name the key."""

import numpy as np
import pytest

from ppc_gym.control.gain_sets import build_controller, list_gain_sets, load_gain_set

W1 = np.full(7, 0.05)


@pytest.mark.parametrize("name", list_gain_sets())
def test_every_shipped_gain_set_builds_a_controller(name):
    gains = load_gain_set(name)
    ctrl = build_controller(gains, 7, W1, 1e-3, effort_limit=np.full(7, 50.0))
    assert ctrl.name == gains.controller
    tau = ctrl(0.5, np.zeros(7), np.zeros(7), np.full(7, 0.01), np.zeros(7))
    assert np.all(np.isfinite(tau))


def test_paper_values_are_where_the_paper_puts_them():
    case2 = load_gain_set("ppc_paper_case2").values
    assert (case2["w2"][0], case2["a"][0], case2["c"][0]) == (2.5, 10, 37)  # S0
    assert (case2["w2"][2], case2["a"][2], case2["c"][2]) == (2.5, 10, 30)  # E0
    pid = load_gain_set("pid_paper").values
    assert (pid["P"][0], pid["I"][0], pid["D"][0]) == (700, 0.01, 0.01)
    assert (pid["P"][2], pid["I"][2], pid["D"][2]) == (4500, 35, 1)
    funnel = build_controller(load_gain_set("funnel_paper_case2"), 7, [0.033, 0.05, 0.024] + [0.05] * 4, 1e-3)
    assert funnel.rho_q0[0] == 0.033 and funnel.rho_q0[2] == 0.024  # rho_q follows the task's w1


def test_a_user_file_works(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("controller: ppc\nt_u: 0.3\nw2: 3.0\na: [5, 5, 5, 5, 5, 5, 5]\nc: 20\n")
    ctrl = build_controller(load_gain_set(path), 7, W1, 1e-3)
    assert ctrl.t_u == 0.3 and ctrl.a.tolist() == [5.0] * 7 and ctrl.c.tolist() == [20.0] * 7


@pytest.mark.parametrize(
    "text, message",
    [
        ("controller: lqr\n", r"bad.yaml: key 'controller': expected one of \['funnel', 'pid', 'ppc'\], given 'lqr'"),
        ("controller: ppc\nw2: 3\n", r"bad.yaml: missing keys \['a', 'c'\]"),
        ("controller: ppc\nw2: 3\na: 5\n", r"bad.yaml: missing key 'c'"),
        ("controller: ppc\nw2: 3\na: 5\nc: 5\nkp: 1\n", "bad.yaml: unknown key 'kp'; known: .*'t_u'"),
        (
            "controller: ppc\nw2: 3\na: [5, 5]\nc: 5\n",
            r"bad.yaml: key 'a': expected 7 entries \(one per joint\), given \[5.0, 5.0\]",
        ),
        ("controller: ppc\nw2: 3\na: 5\nc: -5\n", "bad.yaml: key 'c': expected a number greater than 0, given -5"),
        ("controller: ppc\nw2: 3\na: 5\nc: 5\nt_u: soon\n", "t_u"),
        ("controller: pid\nP: 1\nI: x\nD: 1\n", "'I'"),
        ("[1, 2", "not valid YAML"),
    ],
)
def test_malformed_files_name_the_problem(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        build_controller(load_gain_set(path), 7, W1, 1e-3)


def test_unknown_gain_set_lists_the_shipped_ones():
    with pytest.raises(FileNotFoundError, match="ppc_paper_case1"):
        load_gain_set("no_such_set")
