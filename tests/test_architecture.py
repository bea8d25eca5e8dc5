"""The architecture, checked on the source: no module outside ``bwuq/models/`` names a
Bouc-Wen parameter (alpha, beta, gamma, n) other than through the model object (issue 19).

"Naming" is what would tie a module to Bouc-Wen: the name as a string (``"alpha"``,
``flat["beta"]``), as an attribute (``params.gamma``), or as a keyword of a call that
builds or changes parameters (``BoucWen(alpha=...)``, ``spec.params(n=...)``). A local
variable called ``n`` is not a parameter, nor matplotlib's ``alpha=`` transparency.
"""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "bwuq"
NAMES = {"alpha", "beta", "gamma", "n"}
BUILDERS = {"params", "replace", "BoucWen", "from_array"}  # calls whose keywords are parameters


def namings(tree) -> list[tuple[int, str]]:
    """(line, what) of every place ``tree`` names a Bouc-Wen parameter."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in NAMES:
            out.append((node.lineno, repr(node.value)))
        elif isinstance(node, ast.Attribute) and node.attr in NAMES:
            out.append((node.lineno, "." + node.attr))
        elif isinstance(node, ast.Call):
            f = node.func
            called = f.id if isinstance(f, ast.Name) else (f.attr if isinstance(f, ast.Attribute) else "")
            if isinstance(f, ast.Name) or called in BUILDERS:
                out += [(k.lineno, f"{called}({k.arg}=)") for k in node.keywords if k.arg in NAMES]
    return sorted(out)


def outside_models():
    return sorted(p for p in SRC.rglob("*.py") if p.relative_to(SRC).parts[0] != "models")


def test_the_check_sees_each_way_of_naming_a_parameter():
    src = 'a = flat["beta"]\nb = p.gamma\nc = BoucWen(alpha=1.0)\nd = spec.params(n=2)\nax.plot(alpha=0.3)\nn = 3\n'
    assert [w for _, w in namings(ast.parse(src))] == ["'beta'", ".gamma", "BoucWen(alpha=)", "params(n=)"]


@pytest.mark.parametrize("path", outside_models(), ids=lambda p: str(p.relative_to(SRC)))
def test_no_module_outside_models_names_a_boucwen_parameter(path):
    found = namings(ast.parse(path.read_text(), filename=str(path)))
    assert not found, f"{path.relative_to(SRC)} names Bouc-Wen parameters: " + ", ".join(f"line {l}: {w}" for l, w in found)
