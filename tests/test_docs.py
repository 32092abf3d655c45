"""The documentation holds together: every relative link of the README and docs/ pages reaches a file (and
its section, for a #anchor), and no file cites the unshipped specification ("SPEC n") instead of docs/method.md."""

import importlib.util
import inspect
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
PAGES = [ROOT / "README.md", ROOT / "notebooks" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")
# a path of the repository quoted as code: `ppc_gym/control/law.py`, `tuning/search/`, `envs/*.yaml`
CODE_PATH = re.compile(r"`((?:ppc_gym|tuning|envs|assets|docs|tests|notebooks)/[\w./*-]*)`")


def anchors(page: Path) -> set[str]:
    """GitHub's anchors of a page's headings: lower case, punctuation dropped, spaces to hyphens."""
    headings = re.findall(r"^#+ (.+)$", page.read_text(), re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in headings}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_reach_a_file_and_section(page):
    broken = []
    for target in LINK.findall(page.read_text()):
        if re.match(r"[a-z]+:", target):  # http(s), mailto: not checked offline
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f"{target} (no file {dest.relative_to(ROOT) if ROOT in dest.parents else dest})")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target} (no section #{anchor} in {dest.name})")
    assert not broken, f"{page.relative_to(ROOT)}: broken links {broken}"


def test_no_file_cites_the_unshipped_spec():
    cited = []
    for path in [
        *ROOT.glob("ppc_gym/**/*.py"),
        *ROOT.glob("tests/*.py"),
        *ROOT.glob("**/*.md"),
        *ROOT.glob("envs/*.yaml"),
        *ROOT.glob("tuning/**/*.yaml"),
        *ROOT.glob("notebooks/**/*.ipynb"),
    ]:
        if ".venv" in path.parts or path == Path(__file__):
            continue
        for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if re.search(r"\bSPEC\s*(section\s*)?\d", line):
                cited.append(f"{path.relative_to(ROOT)}:{n}")
    assert not cited, f"cite docs/method.md's sections instead of the unshipped SPEC: {cited}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_quoted_repository_paths_exist(page):
    """A file or folder a page names as code is there (a moved module or data folder leaves no stale name)."""
    missing = [
        path
        for path in CODE_PATH.findall(page.read_text())
        if not (any(ROOT.glob(path.rstrip("/"))) if "*" in path else (ROOT / path).exists())
    ]
    assert not missing, f"{page.relative_to(ROOT)} names paths that are not in the repository: {missing}"


def _make_api():
    spec = importlib.util.spec_from_file_location("make_api", ROOT / "docs" / "make_api.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_api_md_is_generated_from_the_docstrings():
    """docs/api.md is what docs/make_api.py writes from the public API's docstrings: after editing one, run
    `python docs/make_api.py`."""
    assert (ROOT / "docs" / "api.md").read_text() == _make_api().render(), "stale: run python docs/make_api.py"


# objects of docs/api.md whose docstrings are rendered as they are, not yet numpydoc (none since issue 25)
NOT_YET_NUMPYDOC: set[str] = set()


def test_the_public_api_documents_its_parameters_and_returns_numpydoc_style():
    """Each function of docs/api.md has a Parameters section (if it takes any) and a Returns section, each
    class Parameters or Attributes, every parameter named in it."""
    make_api, lacking = _make_api(), []
    for _, _, paths in make_api.API:
        for path in paths:
            if path in NOT_YET_NUMPYDOC:
                continue
            obj = make_api._object(path)
            doc = inspect.getdoc(obj) or ""
            sections = {s for s in make_api.SECTIONS if re.search(rf"^{s}\n-+$", doc, re.M)}
            params = [p for p in inspect.signature(obj).parameters if p != "self"]
            if inspect.isclass(obj):
                if not sections & {"Parameters", "Attributes"}:
                    lacking.append(f"{path}: no Parameters or Attributes")
                continue
            if params and "Parameters" not in sections:
                lacking.append(f"{path}: no Parameters")
            if "Returns" not in sections:
                lacking.append(f"{path}: no Returns")
            block = re.search(r"^Parameters\n-+\n(.*?)(?:^\w[\w ]*\n-+$|\Z)", doc, re.M | re.S)
            heads = [line for line in (block.group(1) if block else "").splitlines() if line and not line[0].isspace()]
            names = {n.strip().lstrip("*") for line in heads for n in line.partition(" : ")[0].split(",")}
            lacking += [f"{path}: parameter {p!r} not described" for p in params if p not in names]
    assert not lacking, lacking
