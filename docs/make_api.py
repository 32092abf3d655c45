"""Writes docs/api.md from the public API's docstrings (numpydoc: Parameters, Returns, ...):
`python docs/make_api.py`. tests/test_docs.py fails when docs/api.md is not what this writes."""

from __future__ import annotations

import importlib
import inspect
import re
import sys
from pathlib import Path

PAGE = Path(__file__).with_name("api.md")
# (section, introduction, objects as module:name), in the page's order
API = [
    (
        "Environments",
        "`gym.make(ENV_ID, **kwargs)` passes its keyword arguments to the env class; the env ids are the files of "
        "`envs/` ([envs.md](envs.md)).",
        [
            "ppc_gym.envs.tracking:PPCTrackingEnv",
            "ppc_gym.envs.vector:make_ppc_vec_env",
            "ppc_gym:load_policy",
            "ppc_gym.tuning.rl:ShippedPolicy",
            "ppc_gym.tuning.rl:ShippedPolicy.make_env",
            "ppc_gym.tuning.rl:ShippedPolicy.predict",
        ],
    ),
    (
        "Runs",
        "One run, one run folder, many runs ([method.md](method.md), the run format).",
        [
            "ppc_gym.tasks:load_task",
            "ppc_gym.experiment:run",
            "ppc_gym.runs:run_one",
            "ppc_gym.runs:compare",
            "ppc_gym.batch:evaluate_many",
        ],
    ),
    (
        "Tuners",
        "A tuner is a class with `tune(problem) -> Tuned`, registered by name ([tuners.md](tuners.md)).",
        [
            "ppc_gym.tuning.tuners:TuningProblem",
            "ppc_gym.tuning.tuners:Tuned",
            "ppc_gym.tuning.tuners:register",
            "ppc_gym.tuning.tuners:make_tuner",
            "ppc_gym.tuning.optuna:search",
            "ppc_gym.tuning.rl:load_rl_config",
            "ppc_gym.tuning.rl:train_seeds",
            "ppc_gym.comparison:Settings",
            "ppc_gym.comparison:compare_tuners",
        ],
    ),
    (
        "The physical limit",
        "What no torque sequence within the effort limits can beat ([oracle.md](oracle.md)).",
        ["ppc_gym.oracle:physical_limits", "ppc_gym.oracle:limit_on_plant", "ppc_gym.oracle:Limit"],
    ),
]
SECTIONS = ("Parameters", "Returns", "Yields", "Raises", "Attributes", "See Also", "Notes", "Examples")


def _object(path: str):
    module, _, name = path.partition(":")
    obj = importlib.import_module(module)
    for part in name.split("."):  # Class.method
        obj = getattr(obj, part)
    return obj


def _signature(obj) -> str:
    try:
        signature = inspect.signature(obj)
    except (TypeError, ValueError):
        return ""
    params, star = [], False
    for p in signature.parameters.values():  # names and defaults (the docstrings give the types)
        if p.name == "self":
            continue
        if p.kind is p.KEYWORD_ONLY and not star:
            params.append("*")
        star = star or p.kind in (p.KEYWORD_ONLY, p.VAR_POSITIONAL)
        prefix = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "")
        default = "" if p.default is p.empty else f"={p.default!r}"
        params.append(f"{prefix}{p.name}{default}")
    return "(" + ", ".join(params) + ")"


def _markdown(doc: str) -> str:
    """numpydoc to Markdown: a section's underlined title becomes a bold one; `name : type` lines a list item
    with the description that follows, indented, joined to it."""
    lines, out, section = doc.splitlines(), [], None
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.strip() in SECTIONS and i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}:
            section = line.strip()
            out += ["", f"**{section}**", ""]
            i += 2
            continue
        if section in ("Parameters", "Returns", "Yields", "Raises", "Attributes") and line and not line[0].isspace():
            name, _, kind = line.partition(" : ")
            described = []
            i += 1
            while i < len(lines) and (not lines[i] or lines[i][0].isspace()):
                if lines[i].strip():
                    described.append(lines[i].strip())
                i += 1
            kind = f" ({kind.strip()})" if kind.strip() else ""
            out.append(f"- `{name.strip()}`{kind}" + (": " + " ".join(described) if described else ""))
            continue
        out.append("##" + line if line.startswith("#") else line)  # a docstring's headings below the page's
        i += 1
    return re.sub(r"\n{3,}", "\n\n", "\n".join(out)).strip()


def render() -> str:
    parts = [
        "# API",
        "",
        "[Back to the README](../README.md). The public API with its docstrings, written by `python "
        "docs/make_api.py` (`tests/test_docs.py` fails when this page is not what it writes).",
    ]
    for title, intro, paths in API:
        parts += ["", f"## {title}", "", intro]
        for path in paths:
            obj = _object(path)
            module, _, name = path.partition(":")
            kind = "class " if inspect.isclass(obj) else ""
            parts += ["", f"### `{kind}{module}.{name}`" if module != "ppc_gym" else f"### `ppc_gym.{name}`", ""]
            parts += ["```text", f"{name}{_signature(obj)}", "```", ""]
            parts.append(_markdown(inspect.getdoc(obj) or "(no docstring)"))
    return "\n".join(parts).rstrip() + "\n"


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parents[1]))
    PAGE.write_text(render())
    print(f"wrote {PAGE}")
