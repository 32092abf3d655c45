"""Imports point one way (docs/architecture.md, "Layers"): no module of ppc_gym imports, at module level or
inside a function, a module of a higher layer, nor of a higher step within its layer (or its package) where
that is ordered; and no two modules of ppc_gym import each other, directly or around a circle."""

import ast
import json
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).parents[1] / "ppc_gym"
# The layers of docs/architecture.md, lowest first, by top-level module or subpackage; a layer of several
# steps is ordered within (a step imports only its own and lower steps).
LAYERS = [
    (
        "foundations",
        [
            {
                "_startup",
                "_version",
                "_headless_gl",
                "checks",
                "atomic",
                "data",
                "settings",
                "config",
                "interrupts",
                "progress",
                "verdict",
            }
        ],
    ),
    ("control and plant", [{"control", "plant"}]),  # the laws (pure numpy) and the MuJoCo plant
    ("compiled loop", [{"_events"}, {"_kernels"}, {"compiled"}]),  # compiled loads the kernels on first use
    ("design", [{"design"}]),  # the study's constants: variants, payloads, t_u
    ("planning", [{"planning"}]),
    ("tasks", [{"tasks"}]),
    ("run layer", [{"experiment", "runs", "batch", "rollout", "results", "plots"}]),
    (
        "envs, tuners and studies",
        [
            {"envs"},
            {"tuning"},
            {"oracle", "oracle_pick", "hindsight"},
            {"comparison"},
            {"labs", "t_u_sweep", "bench", "bench_planning", "bench_tuning", "pick_report"},
        ],
    ),
    ("CLI", [{"cli"}]),
]
# Packages ordered within: each module imports only its own and lower steps; the package's __init__ ("")
# re-exports them, above all of them.
PACKAGE_STEPS = {
    "ppc_gym.cli": [{"args", "output"}, {"runs", "oracle", "tune", "rl", "tuners"}, {""}, {"__main__"}],
    "ppc_gym.tuning.rl": [{"settings"}, {"envs"}, {"training"}, {"evaluation"}, {"shipping"}, {"tuners"}, {""}],
    "ppc_gym.oracle": [{"problem"}, {"solve"}, {"bounds"}, {"cache"}, {"limits"}, {"rows"}, {""}],
    "ppc_gym.tuning.optuna": [{"space"}, {"objective"}, {"storage"}, {"study"}, {"report"}, {""}],
}
STEP = {}  # name -> (layer, step)
for _i, (_, _steps) in enumerate(LAYERS):
    for _j, _names in enumerate(_steps):
        STEP.update({name: (_i, _j) for name in _names})


def _modules() -> dict[str, Path]:
    """Every module of the package by dotted name (a package by its own name)."""
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = ("ppc_gym", *path.with_suffix("").relative_to(PACKAGE).parts)
        found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


MODULES = _modules()


def _imports(module: str, path: Path):
    """The ppc_gym modules that `module` imports anywhere in its file (inside functions too): `from A import B`
    names the module A.B where B is one, else A; relative imports are resolved."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            if base == "ppc_gym" or base.startswith("ppc_gym."):
                for alias in node.names:
                    yield f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names if a.name == "ppc_gym" or a.name.startswith("ppc_gym."))


GRAPH = {m: sorted({o for o in _imports(m, p) if o != m and o in MODULES}) for m, p in MODULES.items()}


def _step(module: str):
    """The (layer, step) of a ppc_gym module; None for the package itself (its __init__ registers the envs;
    importing any module of it runs that first anyway)."""
    parts = module.split(".")
    return STEP.get(parts[1]) if len(parts) > 1 else None


def _package_step(module: str):
    """(package, step) of a module of an ordered package, else None."""
    for package, steps in PACKAGE_STEPS.items():
        if module == package or module.startswith(package + "."):
            name = module[len(package) + 1 :]
            return package, next((j for j, names in enumerate(steps) if name in names), None)
    return None


def test_every_module_has_a_layer():
    modules = {p.relative_to(PACKAGE).parts[0].removesuffix(".py") for p in PACKAGE.rglob("*.py")} - {"__init__"}
    assert modules <= set(STEP), f"place {sorted(modules - set(STEP))} in a layer (here and in docs/architecture.md)"
    unplaced = [m for m in MODULES if _package_step(m) is not None and _package_step(m)[1] is None]
    assert not unplaced, f"place {unplaced} in a step of PACKAGE_STEPS (here and in docs/architecture.md)"


def test_imports_point_down():
    upward = []
    for module, others in GRAPH.items():
        mine = _step(module)
        for other in others:
            inner, theirs_inner = _package_step(module), _package_step(other)
            if inner and theirs_inner and inner[0] == theirs_inner[0] and theirs_inner[1] > inner[1]:
                upward.append(f"{module} imports {other}: a higher step within the package {inner[0]}")
            theirs = _step(other)
            if mine is not None and theirs is not None and theirs > mine:
                where = "layer" if theirs[0] > mine[0] else f"step within the layer {LAYERS[mine[0]][0]!r}"
                upward.append(f"{module} {mine} imports {other} {theirs}: a higher {where}")
    assert not upward, upward


def _circles(graph: dict[str, list[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index, low, on_stack, stack, found, counter = {}, {}, set(), [], [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(graph[root]))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter[0]
                    counter[0] += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(graph[child])))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        found.append(sorted(component))
    return found


def test_no_import_circles():
    """A circle (A imports B imports ... A) is an error, wherever the imports sit: one inside a function
    only defers it."""
    circles = _circles(GRAPH)
    arrows = [[f"{a} -> {b}" for a in c for b in GRAPH[a] if b in c] for c in circles]
    assert not circles, arrows


def test_the_checks_see_circles_and_upward_arrows():
    """The checks themselves: a made-up circle is found, and `from ppc_gym import compiled` is an arrow to
    ppc_gym.compiled (not to the package)."""
    assert _circles({"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}) == [["a", "b", "c"]]
    assert _circles({"a": ["b"], "b": []}) == []
    assert "ppc_gym.compiled" in GRAPH["ppc_gym.planning.mj_collision"]
    assert _step("ppc_gym.compiled") > _step("ppc_gym._kernels") > _step("ppc_gym._events")
    assert _package_step("ppc_gym.tuning.rl.tuners") > _package_step("ppc_gym.tuning.rl.settings")
    assert _package_step("ppc_gym.tuning.rl_report") is None


# (BUDGET_SIM_S is left out: hindsight.py has a budget of its own by that name, another quantity)
DESIGN = {"VARIANTS", "TRAIN_PAYLOADS", "HELD_OUT_PAYLOADS", "DEFAULT_TUNERS", "DEFAULT_SEEDS", "T_U", "T_END"}


def test_the_design_constants_are_defined_once_in_design():
    """The study's constants live in ppc_gym/design.py alone (t_u there is the law's DEFAULT_T_U); every other
    module imports them, none keeps a copy."""
    copies = []
    for module, path in MODULES.items():
        for node in ast.parse(path.read_text()).body:
            targets = (
                node.targets
                if isinstance(node, ast.Assign)
                else [node.target]
                if isinstance(node, ast.AnnAssign)
                else []
            )
            names = {t.id for t in targets if isinstance(t, ast.Name)}
            if names & DESIGN and module != "ppc_gym.design":
                copies.append(f"{module} defines {sorted(names & DESIGN)}")
    assert not copies, copies


def test_import_and_gym_make_stay_light():
    """What the layers keep lazy stays lazy: `import ppc_gym` loads no simulator, solver, plotting or RL
    library, and gym.make of Case 1's env none of torch, stable-baselines3, Optuna, its database layer,
    casadi, OMPL or matplotlib (measure with `python -X importtime -c "import ppc_gym"`)."""
    code = (
        "import sys, json\n"
        "import ppc_gym\n"
        "first = sorted(sys.modules)\n"
        "import gymnasium as gym\n"
        "gym.make('BaxterFreeSinePPC-v0').close()\n"
        "print(json.dumps([first, sorted(sys.modules)]))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=PACKAGE.parent)
    after_import, after_make = (set(m.split(".")[0] for m in mods) for mods in json.loads(done.stdout))
    heavy = {"torch", "stable_baselines3", "optuna", "sqlalchemy", "casadi", "ompl", "matplotlib"}
    loaded = after_import & (heavy | {"mujoco", "numba", "scipy", "fcl", "toppra"})
    assert not loaded, f"import ppc_gym loads {sorted(loaded)}"
    assert not after_make & heavy, f"gym.make loads {sorted(after_make & heavy)}"
