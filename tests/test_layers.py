"""Imports point one way (docs/architecture.md, "Layers"): no module of ppc_gym imports, at module level or
inside a function, a module of a higher layer."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).parents[1] / "ppc_gym"
# The layers of docs/architecture.md, lowest first, by top-level module or subpackage.
LAYERS = [
    {"checks", "atomic", "data", "settings", "config", "interrupts", "verdict"},  # utilities, settings, statistics
    {"control", "plant"},  # the laws (pure numpy) and the MuJoCo plant
    {"planning"},
    {"tasks"},
    {"experiment", "runs", "batch", "rollout", "compiled", "_kernels", "results", "plots"},  # the run layer
    {
        "envs",
        "tuning",
        "comparison",
        "oracle",
        "oracle_pick",
        "hindsight",
        "labs",
        "t_u_sweep",
        "bench",
        "bench_planning",
        "bench_tuning",
    },
    {"cli"},
]
LAYER = {name: i for i, names in enumerate(LAYERS) for name in names}


def _layer(module: str) -> int | None:
    """The layer of a ppc_gym module; None for the package itself (its __init__ registers the envs)."""
    parts = module.split(".")
    return LAYER.get(parts[1]) if len(parts) > 1 else None


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("ppc_gym"):
            yield node.module
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names if a.name.startswith("ppc_gym"))


def test_every_module_has_a_layer():
    modules = {p.relative_to(PACKAGE).parts[0].removesuffix(".py") for p in PACKAGE.rglob("*.py")} - {"__init__"}
    assert modules <= set(LAYER), f"place {sorted(modules - set(LAYER))} in a layer (here and in docs/architecture.md)"


def test_imports_point_down():
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module = "ppc_gym." + ".".join(path.with_suffix("").relative_to(PACKAGE).parts).removesuffix(".__init__")
        mine = _layer(module)
        for other in _imports(path):
            theirs = _layer(other)
            if mine is not None and theirs is not None and theirs > mine:
                upward.append(f"{module} (layer {mine}) imports {other} (layer {theirs})")
    assert not upward, upward
