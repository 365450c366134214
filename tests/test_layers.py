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
