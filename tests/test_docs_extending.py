"""docs/extending.md names only what exists: every backquoted path is a file or folder of the
repository, every backquoted call `name()` / `module.name()` / `Class.method()` is defined (in
that module or class's file when the doc qualifies it), every backquoted class, constant and
`Class.attribute` exists. The one exception is the worked example's new module
(`NEW_MODULE`) and what it would define: the doc marks it as not existing yet."""

from __future__ import annotations

import builtins
import importlib
import re
from functools import cache
from pathlib import Path

import casadi
import pydantic
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "bmvsa_ocp"
DOC = ROOT / "docs" / "extending.md"
#: Where the names the doc uses are defined: the package, the tests it models, the scripts.
SEARCHED = (PACKAGE, ROOT / "tests", ROOT / "scripts")
#: The worked example: its module (relative to the package), the names it goes by (the
#: qualifiers of its functions, `stop.force()`, `stop_mod.energy()`), its classes. Described
#: in the doc, not written.
NEW_MODULE = "models/components/stop.py"
NEW_QUALIFIERS = {"stop", "stop_mod"}
NEW_CLASSES = {"StrokeStop"}

PATH = re.compile(r"^[\w.-]+(?:/[\w.-]+)*/?$")
CALL = re.compile(r"^([A-Za-z_][\w.]*)\(.*\)$")
CLASS = re.compile(r"^_?[A-Z][A-Za-z0-9]*[a-z][A-Za-z0-9]*$")
CONSTANT = re.compile(r"^_?[A-Z][A-Z0-9_]+$")
ATTRIBUTE = re.compile(r"^(_?[A-Z][A-Za-z0-9]*)\.([a-z_]\w*)$")


def _text() -> str:
    return DOC.read_text(encoding="utf-8")


def spans() -> list[str]:
    """The doc's inline code spans, fenced blocks left out (their code is the example's)."""
    prose = re.sub(r"^```.*?^```[ \t]*$", "", _text(), flags=re.S | re.M)
    return re.findall(r"`([^`\n]+)`", prose)


@cache
def sources() -> dict[Path, str]:
    return {
        path: path.read_text(encoding="utf-8")
        for root in SEARCHED
        for path in sorted(root.rglob("*.py"))
    }


def _defines(text: str, name: str) -> bool:
    pattern = rf"^\s*(?:def|class)\s+{re.escape(name)}\b|^{re.escape(name)}\s*[:=]"
    return re.search(pattern, text, re.M) is not None


def _files_defining(name: str) -> list[Path]:
    return [path for path, text in sources().items() if _defines(text, name)]


def _external(name: str) -> bool:
    """Builtins (`KeyError`) and pydantic's API (`Field(...)`, `ConfigDict(...)`)."""
    return hasattr(builtins, name) or hasattr(pydantic, name)


def _paths() -> list[str]:
    return [s for s in spans() if "/" in s and "..." not in s and PATH.match(s)]


def _calls() -> list[str]:
    return [m.group(1) for s in spans() if (m := CALL.match(s))]


def test_the_doc_exists_and_marks_the_new_module():
    text = _text()
    assert "## Adding a physics component" in text
    assert f"`{NEW_MODULE}`" in text
    assert "does not exist yet" in text.split(f"`{NEW_MODULE}`", 1)[1][:400]
    assert _paths() and _calls(), "no paths or calls found: the span patterns are broken"


@pytest.mark.parametrize("path", sorted(set(_paths())))
def test_every_path_exists(path):
    if path.rstrip("/") in (NEW_MODULE, f"src/bmvsa_ocp/{NEW_MODULE}"):
        return
    candidates = [ROOT / path, PACKAGE / path]
    if "/" not in path.rstrip("/"):
        candidates += [p for p in sources() if p.name == path]
    assert any(c.exists() for c in candidates), f"docs/extending.md names `{path}`: not found"


def test_every_bare_module_exists():
    for span in spans():
        if re.fullmatch(r"[a-z_]+\.py", span) and span != Path(NEW_MODULE).name:
            assert any(p.name == span for p in sources()), span


def _module_files(stem: str) -> list[Path]:
    return [p for p in sources() if p.stem == stem and p.is_relative_to(PACKAGE)]


@pytest.mark.parametrize("call", sorted(set(_calls())))
def test_every_call_is_defined(call):
    parts = call.split(".")
    if parts[0] in NEW_QUALIFIERS or parts[0] in NEW_CLASSES:
        return
    name = parts[-1]
    if len(parts) == 1:
        assert _external(name) or _files_defining(name), f"`{call}()` is defined nowhere"
        return
    if parts[0] == "ca":
        assert hasattr(casadi, name), call
        return
    qualifier = parts[-2]
    where = _module_files(qualifier) or _files_defining(qualifier)
    assert where, f"`{call}()`: no module or class {qualifier!r}"
    assert any(_defines(sources()[p], name) for p in where), (
        f"`{call}()`: {name!r} is not defined in {[str(p.relative_to(ROOT)) for p in where]}"
    )


def test_every_class_and_constant_exists():
    for span in set(spans()):
        if span in NEW_CLASSES or not (CLASS.match(span) or CONSTANT.match(span)):
            continue
        assert _external(span) or _files_defining(span), f"`{span}` is defined nowhere"


def _class_object(name: str):
    for path in _files_defining(name):
        if path.is_relative_to(PACKAGE):
            parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
            module = importlib.import_module(".".join(p for p in parts if p != "__init__"))
            if isinstance(getattr(module, name, None), type):
                return getattr(module, name)
    return None


def test_every_class_attribute_exists():
    for span in set(spans()):
        m = ATTRIBUTE.match(span)
        if not m or m.group(1) in NEW_CLASSES:
            continue
        cls = _class_object(m.group(1))
        assert cls is not None, f"`{span}`: no class {m.group(1)!r} in the package"
        attr = m.group(2)
        fields = {**getattr(cls, "model_fields", {}), **getattr(cls, "__dataclass_fields__", {})}
        assert hasattr(cls, attr) or attr in fields, f"`{span}`: {cls.__name__} has no {attr!r}"


def test_the_readme_and_the_site_link_the_doc():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "(docs/extending.md)" in readme
    inputs = (ROOT / "docs" / "input-files.md").read_text(encoding="utf-8")
    section = inputs.split("## Physics components", 1)[1].split("\n## ", 1)[0]
    assert "(extending.md)" in section
    assert "extending.md" in (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
