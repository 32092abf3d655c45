"""The compiled closed loop (ppc_gym.compiled) against the Python loop it transcribes."""

import mujoco
import numpy as np
import pytest

from ppc_gym import compiled
from ppc_gym.control import ProposedPPC
from ppc_gym.experiment import make_plant, resolve_gains
from ppc_gym.planning.trajectory import from_arrays
from ppc_gym.plant import Plant
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.rollout import ClosedLoop, EventRule
from ppc_gym.tasks import load_task
from ppc_gym.control.gain_sets import build_controller

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba or the mjData layout probe unavailable")


def _loop(task, options, compiled_loop, duration_s=None):
    plant = make_plant(task, options, 0)
    reference = task.reference(plant.dt)
    if duration_s is not None:
        steps = int(round(duration_s / plant.dt)) + 1
        reference = from_arrays(reference.t[:steps], reference.q[:steps], plant.dt)
    law = build_controller(resolve_gains(task, "ppc"), plant.n, task.w1(plant.dt), plant.dt, plant.effort_limit)
    return ClosedLoop(plant, law, reference, compiled=compiled_loop)


def _assert_same(a: dict, b: dict):
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].shape == b[key].shape, key
        assert np.array_equal(a[key], b[key]), f"{key} differs by {np.abs(a[key] - b[key]).max()}"


@pytest.mark.parametrize(
    "case,payload,options",
    [
        ("case1", 0.0, None),
        ("case1", 1.8, None),
        ("case1", 1.8, PlantOptions(command_delay=True)),
        ("case1", 0.0, PlantOptions(q_noise_std=1e-3, dq_noise_std=1e-2, command_delay=True)),
        ("case2", 0.0, None),
        ("case2", 0.0, PlantOptions(command_delay=True)),
        ("case3", 1.8, PlantOptions(command_delay=True)),
        ("case1", 1.8, PlantOptions(command_delay=2)),  # the comparison's held-out conditions
        ("case1", 2.2, PlantOptions(link_mass_scale=1.2, damping=1.4, frictionloss=1.0, armature=0.03)),
    ],
)
def test_compiled_trace_equals_python_trace_bit_for_bit(case, payload, options):
    task = load_task(case)
    traces = []
    for compiled_loop in (False, True):
        loop = _loop(task, options, compiled_loop)
        assert loop.compiled is compiled_loop
        loop.reset(payload_kg=payload, seed=3)
        loop.run()
        assert loop.k == loop.steps
        traces.append(loop.arrays())
    _assert_same(*traces)
    assert np.abs(traces[0]["tau"]).max() > 1.0  # the law did work: the comparison is not of zeros


def test_compiled_law_functions_equal_the_law_module_bit_for_bit():
    """numba.njit of ppc_gym.control.law's functions (the compiled loop's law) returns exactly what the
    Python functions return: inside, on the edge of and far outside the domain, before and after t_u."""
    from ppc_gym import _kernels
    from ppc_gym.control import law

    rng = np.random.default_rng(4)
    for _ in range(2000):
        t, t_u = rng.uniform(0, 0.3), rng.choice([0.05, 0.1, 0.2])
        w1, w2, a, c = rng.uniform(0.01, 0.2), rng.uniform(0.5, 5.0), rng.uniform(1, 100), rng.uniform(1, 300)
        e, dq = rng.normal(0, w1), rng.normal(0, 2 * w2)  # |e| past w1 and |lambda2| past w2 in part
        al = law.alpha(t, t_u)
        assert _kernels.alpha(t, t_u) == al
        assert _kernels.LAW["chi"](al * e, w1) == law.chi(al * e, w1)
        assert _kernels.LAW["torque"](dq, w2, c) == law.torque(dq, w2, c)
        assert _kernels.joint_law(al, e, dq, w1, w2, a, c) == law.joint_law(al, e, dq, w1, w2, a, c)
    assert _kernels.LAW["guard"](1.5) == law.guard(1.5) == (law.RATIO_MAX, True)


def test_compiled_loop_follows_the_reference_law_ppc_law():
    """Every recorded step of the compiled loop is ppc_law (the law of docs/method.md over all joints)
    at the measured state, bit for bit."""
    from ppc_gym.control import ppc_law

    loop = _loop(load_task("case1"), PlantOptions(dq_noise_std=1e-2), True, duration_s=2.0)
    loop.reset(payload_kg=1.8, seed=1)
    loop.run()
    rec, law, ref = loop.arrays(), loop.controller, loop.reference
    assert rec["domain_violation"].any()  # the start-up leaves the domain: the guard is compared too
    for k in range(0, loop.steps, 7):
        tau, lambda1, lambda2, violation = ppc_law(
            ref.t[k], rec["q"][k], rec["dq"][k], ref.q[k], law.w1, law.w2, law.a, law.c, law.t_u
        )
        np.testing.assert_array_equal(rec["tau_cmd"][k], tau)
        np.testing.assert_array_equal(rec["lambda1"][k], lambda1)
        np.testing.assert_array_equal(rec["lambda2"][k], lambda2)
        np.testing.assert_array_equal(rec["domain_violation"][k], violation)


def test_steps_and_chunks_mix_with_the_same_noise_stream():
    """step() after a compiled chunk uses the noise the chunk drew ahead, in Python's order."""
    task = load_task("case1")
    options = PlantOptions(q_noise_std=1e-3, dq_noise_std=1e-2)
    ref = _loop(task, options, False, duration_s=1.0)
    ref.reset(seed=5)
    ref.run()
    mixed = _loop(task, options, True, duration_s=1.0)
    mixed.reset(seed=5)
    halt = EventRule(t_u=mixed.controller.t_u, halt_limit=np.full(mixed.plant.n, 1e-4))
    cause, counts = mixed.run_chunk(400, halt)  # stops at the first step with |e| > 1e-4
    assert cause == "halt" and counts["halt"] == 1 and 0 < mixed.k < 400
    for _ in range(7):
        mixed.step()
    mixed.run()
    _assert_same(ref.arrays(), mixed.arrays())
    np.testing.assert_array_equal(mixed.controller.lambda2, ref.controller.lambda2)


def test_run_chunk_compiled_counts_and_stops_as_the_python_rule():
    task = load_task("case1")
    outcomes = []
    for compiled_loop in (False, True):
        loop = _loop(task, None, compiled_loop, duration_s=3.0)
        loop.controller.set_gains(w2=0.05)  # so tight that lambda2 leaves its domain
        loop.reset(seed=0)
        rule = EventRule(t_u=loop.controller.t_u, stop_on_domain=False, stop_on_bound=True)
        chunks = []
        while loop.k < loop.steps:
            cause, counts = loop.run_chunk(250, rule)
            chunks.append((loop.k, cause, counts))
            if cause is not None:
                break
        outcomes.append((chunks, loop.arrays()))
    assert outcomes[0][0] == outcomes[1][0]
    assert sum(c["domain"] + c["bound"] for _, _, c in outcomes[0][0]) > 0
    _assert_same(outcomes[0][1], outcomes[1][1])


ARM_AND_WALL = """
<mujoco><compiler angle="radian"/><option timestep="0.001"/>
  <worldbody>
    <geom name="wall" type="box" pos="0.35 0.3 0" size="0.2 0.02 0.2"/>
    <body name="link"><joint name="j" type="hinge" axis="0 0 1" range="-3 3"/>
      <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.03" mass="1"/></body>
  </worldbody>
  <actuator><motor joint="j" ctrlrange="-20 20"/></actuator>
</mujoco>"""


def test_compiled_loop_sees_the_contacts_the_plant_sees():
    """The arm swings into a wall: contacts read from mjData in place match Plant._in_contact."""
    model = mujoco.MjModel.from_xml_string(ARM_AND_WALL)
    t = np.arange(0, 1.5, 0.001)
    reference = from_arrays(t, (1.2 * np.minimum(t / 0.5, 1.0))[:, None], 0.001)
    traces = []
    for compiled_loop in (False, True):
        plant = Plant(model, options=PlantOptions(gravity_compensation=False))
        law = ProposedPPC(w1=2.0, w2=5.0, a=5.0, c=5.0, t_u=0.2)
        loop = ClosedLoop(plant, law, reference, compiled=compiled_loop)
        loop.reset()
        loop.run()
        traces.append(loop.arrays())
    _assert_same(*traces)
    assert 0 < traces[1]["contact"].sum() < traces[1]["contact"].size
    assert traces[1]["contact"][-1]  # the last sample's contact: its state's, found without integrating


def test_compiled_true_for_a_law_it_does_not_compile_is_an_error():
    task = load_task("case1")
    plant = make_plant(task)
    pid = build_controller(resolve_gains(task, "pid"), plant.n, task.w1(plant.dt), plant.dt, plant.effort_limit)
    with pytest.raises(ValueError, match="compiled=True needs the ProposedPPC law"):
        ClosedLoop(plant, pid, task.reference(plant.dt), compiled=True)
    assert ClosedLoop(plant, pid, task.reference(plant.dt)).compiled is False


def test_kernel_cache_entries_older_than_the_law_are_dropped(tmp_path):
    """A kernel inlining law.py must recompile after a law edit: numba would check the kernel's file only."""
    import os

    from ppc_gym._kernels import drop_stale_cache
    from ppc_gym.control import law

    module = tmp_path / "kernels.py"
    module.write_text("")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    law_mtime = os.stat(law.__file__).st_mtime
    stale, fresh, other = cache / "kernels.f-1.py311.nbi", cache / "kernels.f-1.py311.1.nbc", cache / "law.g-2.nbi"
    for path, mtime in ((stale, law_mtime - 10), (fresh, law_mtime + 10), (other, law_mtime - 10)):
        path.write_text("")
        os.utime(path, (mtime, mtime))
    drop_stale_cache(str(module))
    assert not stale.exists() and fresh.exists() and other.exists()
    drop_stale_cache(str(tmp_path / "absent" / "kernels.py"))  # no cache folder: nothing to do, no error


def test_the_layout_probe_gives_one_answer_and_its_retries_find_it_whatever_memory_holds():
    """A single probe is fooled now and then by what its memory holds (about 1 in 25 with other models and
    arrays allocated around it), which once sent whole comparisons to the Python loop; every probe that
    succeeds gives the same offsets, and the retried `_layout` always finds them."""
    import numpy as np

    from ppc_gym import compiled as fast
    from ppc_gym.experiment import make_plant
    from ppc_gym.tasks import load_task

    task = load_task("case1")
    plants = [make_plant(task) for _ in range(3)]  # other models' memory around the probes
    found, churn = [], []
    for i in range(200):
        found.append(fast._probe())
        churn.append(np.random.default_rng(i).random(1000 * (i % 7)))
    answers = {tuple(sorted(f.items())) for f in found if f is not None}
    assert len(answers) == 1 and len(plants) == 3
    expected = dict(next(iter(answers)))
    assert all(fast._layout.__wrapped__() == expected for _ in range(20))
