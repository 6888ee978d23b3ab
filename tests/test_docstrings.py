"""Every public module, function, class and method of the package says what it does and why
(the charter: docstrings that say what and why). Public: no leading underscore; methods of
public classes, properties included; dunder methods excepted."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "bmvsa_ocp"
DEFS = (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)


def undocumented(path: Path) -> list[str]:
    """`file:line name` of each public definition in `path` without a docstring."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    where = path.relative_to(PACKAGE.parent)
    missing = [] if ast.get_docstring(tree) else [f"{where}: module"]
    for node in tree.body:
        if not isinstance(node, DEFS) or node.name.startswith("_"):
            continue
        if not ast.get_docstring(node):
            missing.append(f"{where}:{node.lineno} {node.name}")
        if isinstance(node, ast.ClassDef):
            for item in node.body:
                public = isinstance(item, DEFS) and not item.name.startswith("_")
                if public and not ast.get_docstring(item):
                    missing.append(f"{where}:{item.lineno} {node.name}.{item.name}")
    return missing


def test_every_public_definition_has_a_docstring():
    modules = sorted(PACKAGE.rglob("*.py"))
    assert len(modules) > 20
    missing = [entry for path in modules for entry in undocumented(path)]
    assert not missing, "public definitions without a docstring:\n" + "\n".join(missing)


def test_the_check_sees_a_missing_docstring(tmp_path, monkeypatch):
    pkg = tmp_path / "bmvsa_ocp"
    pkg.mkdir()
    (pkg / "m.py").write_text(
        '"""Module."""\n\ndef f():\n    pass\n\nclass C:\n    """C."""\n\n'
        "    def g(self):\n        pass\n\n    def _h(self):\n        pass\n"
    )
    monkeypatch.setattr(f"{__name__}.PACKAGE", pkg)
    assert undocumented(pkg / "m.py") == ["bmvsa_ocp/m.py:3 f", "bmvsa_ocp/m.py:9 C.g"]
