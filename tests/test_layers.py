"""The import rule of the design: data flows one way, biro_model -> teachers / diffusion -> eval.

Every import in a package's modules counts, those inside functions included."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("biro_model", "mpc_teacher", "rl_teacher", "diffusion", "eval")
FORBIDDEN = {
    "biro_model": {"mpc_teacher", "rl_teacher", "diffusion", "eval"},
    "mpc_teacher": {"rl_teacher", "eval"},
    "rl_teacher": {"mpc_teacher", "eval"},
    "diffusion": {"mpc_teacher", "rl_teacher", "eval"},
}


def project_imports(package: str) -> dict[str, set[str]]:
    """module path -> the project packages it imports."""
    found = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
        found[str(path.relative_to(ROOT))] = names & set(PACKAGES)
    return found


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_import_runs_against_the_data_flow(package):
    bad = {module: sorted(names & FORBIDDEN[package]) for module, names in project_imports(package).items()}
    assert not {m: n for m, n in bad.items() if n}, f"{package} imports what sits above it"


def test_the_rule_sees_lazy_imports():
    imports = project_imports("eval")
    assert "rl_teacher" in imports["eval/controllers.py"]  # imported inside a function (_build_rl)


def test_the_layout_page_lists_every_module():
    """docs/layout.md names each module of the five packages once, and no module that is gone."""
    import re

    listed = re.findall(r"^- `([\w/]+\.py)`", (ROOT / "docs" / "layout.md").read_text(), flags=re.M)
    present = sorted(str(p.relative_to(ROOT)) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))
    assert sorted(listed) == present


def test_files_and_functions_a_reader_takes_in_at_once():
    """No module over 400 lines, no function over about 80 (85 with its docstring)."""
    too_long = []
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            text = path.read_text()
            if len(text.splitlines()) > 400:
                too_long.append(f"{path.relative_to(ROOT)}: {len(text.splitlines())} lines")
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    length = node.end_lineno - node.lineno + 1
                    if length > 85:
                        too_long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {length} lines")
    assert not too_long, too_long
