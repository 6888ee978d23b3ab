"""The README and the documentation site (docs/) are executed: every code block runs (or is
checked) here, and their references — the input-file fields, the table columns, the CLI, the
layout, the anchors the code cites — are checked against the code.

Pages: README.md and every docs/**/*.md, with the files they include (`--8<-- "PATH"`, the
snippets of mkdocs.yml) read in. A block that appears on two pages runs once.

How each block is exercised, by its info string:
- `python`: run in a subprocess, in a temporary copy of problems/, scripts/ and docs/ (so
  nothing is written into the repository); it must exit 0.
- `python fragment`: a piece of code that the page describes but the package does not contain
  (docs/extending.md's worked example); it must compile.
- `bash`: every command runs in that temporary copy and must exit 0. `bmvsa-ocp ARGS` runs as
  `python -m bmvsa_ocp.cli ARGS`; `python3 scripts/X.py` runs the copy's script. The set-up
  commands are CI's own: `python3 -m pip install ...` and `python3 -m pytest` are checked to be
  what `.ci/run` runs (which installs into a fresh environment and runs this suite).
- `bash long`: the same, but on shrunk copies of the files named (one case of a batch, one
  design of a study, 0.05 s of a closed-loop scenario), and scripts with `--dry-run`: the same
  command lines and code paths in seconds (the full runs are tests/test_sweep.py,
  tests/test_results_drift.py and scripts/regenerate_results.py).
- `bash bench`: a benchmark (minutes, measured, never asserted): the script exists and its
  `--help` lists every option the command uses.
- `yaml`: written into the copy's problems/ and validated with `bmvsa-ocp validate`.
- `text cli`: the synopsis lists every verb and option of the parser, and nothing else.
- `text layout`: every path exists and every module of the package is listed.
- `bibtex`: agrees with the citation above it.
- `mermaid`: a diagram; every dotted name in it (`spec.load`, `JointOcp.solve`) exists.
Any other info string fails: a new kind of block needs a rule here.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import re
import shlex
import shutil
import subprocess
import sys
import textwrap
from functools import cache
from pathlib import Path

import pytest
import yaml

from bmvsa_ocp import cli
from bmvsa_ocp.models.joint import joint_model
from bmvsa_ocp.ocp.result import column_units

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
#: Every page: the README (the repository's front page), then the site's pages.
PAGES = ("README.md", *sorted(p.relative_to(ROOT).as_posix() for p in DOCS.rglob("*.md")))
#: The README's size limit, in bytes: a front page; the manual is the site.
README_MAX_BYTES = 15_000
BLOCK = re.compile(r"^([ \t]*)```([^\n`]*)\n(.*?)^\1```[ \t]*$", re.S | re.M)
SNIPPET = re.compile(r'^--8<-- "([^"]+)"[ \t]*$', re.M)
RULES = (
    "python",
    "python fragment",
    "bash",
    "bash long",
    "bash bench",
    "yaml",
    "text cli",
    "text layout",
    "bibtex",
    "mermaid",
)


def _include(match: re.Match) -> str:
    """A snippet `PATH`, `PATH:START` or `PATH:START:END` (1-based lines, as pymdownx.snippets)."""
    path, *span = match.group(1).split(":")
    lines = (ROOT / path).read_text(encoding="utf-8").splitlines()
    start = int(span[0]) if span and span[0] else 1
    end = int(span[1]) if len(span) > 1 and span[1] else len(lines)
    return "\n".join(lines[start - 1 : end])


@cache
def page_text(page: str) -> str:
    """A page's Markdown as the site renders it (snippets included)."""
    return SNIPPET.sub(_include, (ROOT / page).read_text(encoding="utf-8"))


TEXT = page_text("README.md")


def blocks() -> list[tuple[str, str, str, int]]:
    """(page, info string, body, line number) of every fenced block of every page."""
    out = []
    for page in PAGES:
        text = page_text(page)
        for m in BLOCK.finditer(text):
            body = textwrap.dedent(m.group(3))
            out.append((page, m.group(2).strip(), body, text.count("\n", 0, m.start()) + 1))
    return out


def blocks_of(*infos: str, page: str | None = None) -> list:
    """pytest parameters for the blocks with these info strings (each distinct block once);
    `long` ones are `slow`."""
    seen, params = set(), []
    for where, info, body, line in blocks():
        if info not in infos or (page is not None and where != page) or (info, body) in seen:
            continue
        seen.add((info, body))
        marks = [pytest.mark.slow] if info.endswith(" long") else []
        params.append(pytest.param(body, info, id=f"{where}:{line}", marks=marks))
    return params


def load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_block_has_a_rule():
    infos = [(page, info) for page, info, _, _ in blocks()]
    assert infos, "no code blocks found"
    unknown = sorted({f"{page}: {info!r}" for page, info in infos if info not in RULES})
    assert not unknown, f"blocks without a rule in tests/test_docs.py: {unknown}"
    for page in PAGES:  # an unclosed or mis-indented fence would hide blocks from the rules
        fences = re.findall(r"^[ \t]*```", page_text(page), re.M)
        found = sum(1 for p, *_ in blocks() if p == page)
        assert len(fences) == 2 * found, f"{page}: unmatched ``` fences"


# ------------------------------------------------------------------------- running blocks
@pytest.fixture
def workdir(tmp_path) -> Path:
    """A scratch copy of the inputs; commands write their results/ here."""
    for name in ("problems", "scripts", "docs"):
        shutil.copytree(ROOT / name, tmp_path / name)
    return tmp_path


def _env() -> dict:
    path = os.pathsep.join(filter(None, [str(ROOT / "src"), os.environ.get("PYTHONPATH")]))
    return {**os.environ, "PYTHONPATH": path, "MPLBACKEND": "Agg"}


def _run(argv: list[str], cwd: Path, what: str) -> str:
    proc = subprocess.run(argv, cwd=cwd, env=_env(), capture_output=True, text=True, check=False)
    assert proc.returncode == 0, (
        f"documented command failed ({proc.returncode}): {what}\n{proc.stdout[-2000:]}\n"
        f"{proc.stderr[-3000:]}"
    )
    return proc.stdout


def shrink(path: Path) -> None:
    """A fast variant of an input file: one case, one design, or 0.05 s of closed loop."""
    doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    batch = doc.get("batch") or {}
    for key, values in (batch.get("sweep") or {}).items():
        batch["sweep"][key] = values[:1]
    if batch.get("cases") and not batch.get("sweep"):
        batch["cases"] = batch["cases"][:1]
    if "scenario" in doc:
        doc["scenario"]["duration"] = 0.05
        if doc.get("cases"):  # one case (a later one may inject a fault after 0.05 s)
            doc["cases"] = doc["cases"][:1]
        for case in doc.get("cases", []):
            if "scenario.duration" in case.get("set", {}):
                case["set"]["scenario.duration"] = 0.05
    if "designs" in doc:
        doc["designs"]["sweep"] = {k: v[:1] for k, v in doc["designs"]["sweep"].items()}
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")


def _ci() -> str:
    return (ROOT / ".ci" / "run").read_text(encoding="utf-8")


def _ci_runs(fragment: str) -> None:
    assert fragment in _ci(), f"the documented set-up step {fragment!r} is not what .ci/run runs"


#: How .ci/run installs the repository: editable, with extras.
CI_INSTALL = re.compile(r'^python3 -m pip install --quiet -e "\.\[([a-z,]+)\]"$', re.M)


def check_install(args: list[str]) -> None:
    """`pip install -e .[extras]` of this repository: the extras exist, and CI installs the
    package the same way (editable, with the test extras among others) before the suite."""
    assert args[0] == "-e" and len(args) == 2, args
    target = re.fullmatch(r"\.(?:\[([a-z,]+)\])?", args[1])
    assert target, f"expected an install of the repository itself, got {args[1]!r}"
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")  # (tomllib: 3.11+)
    assert 'bmvsa-ocp = "bmvsa_ocp.cli:main"' in pyproject
    extras = pyproject.split("[project.optional-dependencies]", 1)[1].split("\n[", 1)[0]
    for extra in (target.group(1) or "").split(","):
        assert not extra or re.search(rf"^{extra} = \[", extras, re.M), extra
    installed = CI_INSTALL.search(_ci())
    assert installed, ".ci/run does not install the repository editable with its extras"
    assert set((target.group(1) or "").split(",")) - {""} <= set(installed.group(1).split(","))


def run_command(words: list[str], cwd: Path, long: bool) -> None:
    line = shlex.join(words)
    if words[:4] == ["python3", "-m", "pip", "install"]:
        check_install(words[4:])
    elif words[:3] == ["python3", "-m", "pytest"]:
        _ci_runs(line)
    elif words[0] == "bmvsa-ocp":
        if long:
            for word in words[1:]:
                if word.endswith((".yaml", ".yml")):
                    shrink(cwd / word)
        _run([sys.executable, "-m", "bmvsa_ocp.cli", *words[1:]], cwd, line)
    elif words[0] == "python3" and words[1].startswith("scripts/"):
        _run([sys.executable, *words[1:], *(["--dry-run"] if long else [])], cwd, line)
    else:
        pytest.fail(f"no rule to run the documented command {line!r}")


def commands(body: str) -> list[list[str]]:
    """The command lines of a shell block: comments dropped, backslash continuations joined, `&&`
    split."""
    out = []
    for line in body.replace("\\\n", " ").splitlines():
        line = re.sub(r"\s+#.*$", "", line).strip()
        if line and not line.startswith("#"):
            out += [shlex.split(part) for part in line.split("&&")]
    return out


@pytest.mark.parametrize(("body", "info"), blocks_of("bash", "bash long"))
def test_shell_block(body, info, workdir):
    words = commands(body)
    assert words, "empty shell block"
    for command in words:
        run_command(command, workdir, long=info == "bash long")


@pytest.mark.parametrize(("body", "info"), blocks_of("bash bench"))
def test_benchmark_block_names_a_script_and_its_options(body, info):
    words = commands(body)
    assert words, "empty shell block"
    for command in words:
        assert command[0] in ("python", "python3") and command[1].startswith("benchmarks/")
        script = ROOT / command[1]
        assert script.is_file(), command[1]
        usage = _run([sys.executable, str(script), "--help"], ROOT, f"{command[1]} --help")
        for option in (w.split("=")[0] for w in command[2:] if w.startswith("--")):
            assert re.search(rf"{re.escape(option)}\b", usage), f"{command[1]}: no {option}"


@pytest.mark.parametrize(("body", "info"), blocks_of("python"))
def test_python_block(body, info, workdir):
    _run([sys.executable, "-c", body], workdir, body.splitlines()[0])


@pytest.mark.parametrize(("body", "info"), blocks_of("python fragment"))
def test_python_fragment_compiles(body, info):
    compile(body, "<fragment>", "exec")


@pytest.mark.parametrize(("body", "info"), blocks_of("yaml"))
def test_yaml_block_is_a_valid_input_file(body, info, workdir, capsys):
    path = workdir / "problems" / f"doc_{abs(hash(body)) % 10**8}.yaml"
    path.write_text(body, encoding="utf-8")
    assert cli.main(["validate", str(path)]) == cli.EXIT_OK, capsys.readouterr().err


def _resolve(dotted: str) -> bool:
    """`module.name…` of the package, or `Class.attribute` of a class defined in it."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module("bmvsa_ocp." + ".".join(parts[:cut]))
        except ImportError:
            continue
        break
    else:
        if not parts[0][:1].isupper():
            return False
        cut, obj = 1, _package_class(parts[0])
        if obj is None:
            return False
    for attr in parts[cut:]:
        if not hasattr(obj, attr):
            return False
        obj = getattr(obj, attr)
    return True


def _package_class(name: str):
    for path in sorted((ROOT / "src" / "bmvsa_ocp").rglob("*.py")):
        if re.search(rf"^class {name}\b", path.read_text(encoding="utf-8"), re.M):
            parts = path.relative_to(ROOT / "src").with_suffix("").parts
            module = importlib.import_module(".".join(p for p in parts if p != "__init__"))
            return getattr(module, name)
    return None


@pytest.mark.parametrize(("body", "info"), blocks_of("mermaid"))
def test_diagram_names_what_exists(body, info):
    names = re.findall(r"\b([A-Za-z_]+(?:\.[A-Za-z_]+)+)\b", body)
    names = [n for n in names if not n.endswith((".yaml", ".csv", ".json", ".py"))]
    assert names, "the diagram names nothing"
    missing = [n for n in names if not _resolve(n)]
    assert not missing, f"the diagram names what does not exist: {missing}"


# ------------------------------------------------------------------ references to the code
def test_field_reference_is_the_models():
    ref = load_script("field_reference")
    generated = ref.render()
    assert generated in page_text("docs/field-reference.md"), (
        "docs/field-reference.md differs from the models: run "
        "`python3 scripts/field_reference.py --write`"
    )
    rows = [row for table in ref.all_rows().values() for row in table]
    undocumented = [row[0] for row in rows if not row[3].strip()]
    assert not undocumented, f"fields without a unit/meaning (describe them): {undocumented}"
    for key in ref.NOTES:  # no note for a field that no longer exists
        cls_name, field = key.split(".")
        cls = _model_class(cls_name)
        assert cls is not None and field in cls.model_fields, f"stale NOTES entry {key!r}"


def _model_class(name: str):
    import bmvsa_ocp.ocp.kinds as kinds
    import bmvsa_ocp.ocp.problems as problems
    import bmvsa_ocp.signals as signals
    import bmvsa_ocp.sim.scenario as scenario
    import bmvsa_ocp.spec as spec
    import bmvsa_ocp.studies.study as study

    for module in (spec, scenario, study, kinds, problems, signals):
        if isinstance(getattr(module, name, None), type):
            return getattr(module, name)
    return None


def test_column_table_lists_every_column_with_its_unit():
    text = page_text("docs/outputs.md")
    section = text.split("## Trajectory tables", 1)[1].split("\n## ", 1)[0]
    listed = {}
    for cells in re.findall(r"^\| (`[^|]+`) \| ([^|]+) \|", section, re.M):
        for column in re.findall(r"`([^`]+)`", cells[0]):
            listed[column] = cells[1].strip()
    assert listed == column_units(joint_model())


def _parser_options() -> dict[str, set[str]]:
    parser = cli._parser()
    verbs = next(a for a in parser._actions if a.dest == "command").choices
    out = {"": {o for a in parser._actions for o in a.option_strings if o.startswith("--")}}
    for verb, sub in verbs.items():
        out[verb] = {o for a in sub._actions for o in a.option_strings if o.startswith("--")}
    return out


@pytest.mark.parametrize(("body", "info"), blocks_of("text cli"))
def test_cli_synopsis_is_the_parser(body, info):
    expected = _parser_options()
    written: dict[str, set[str]] = {}
    for line in body.splitlines():
        words = line.split()
        verb = words[1] if len(words) > 1 and not words[1].startswith("-") else ""
        written.setdefault(verb, set()).update(re.findall(r"--[a-z][a-z-]*", line))
    for verb in expected:
        expected[verb].discard("--help")
        written.get(verb, set()).discard("--help")
    assert written == expected
    text = next(page_text(p) for p, i, b, _ in blocks() if (i, b) == (info, body))
    for verb, options in expected.items():  # and each has a row in the options table
        for option in options if verb else ():
            assert f"| `{verb} {option}" in text, f"{verb} {option} missing from the table"
        assert verb == "" or f"| `{verb} FILE` |" in text, f"{verb} missing from the table"


@pytest.mark.parametrize(("body", "info"), blocks_of("text layout"))
def test_layout_exists_and_is_complete(body, info):
    paths = [line.split()[0] for line in body.splitlines() if line and not line[0].isspace()]
    for path in paths:
        assert (ROOT / path).exists(), path
    for module in sorted((ROOT / "src" / "bmvsa_ocp").rglob("*.py")):
        if module.name != "__init__.py":
            assert module.name in body, f"{module.relative_to(ROOT)} missing from the layout"


@pytest.mark.parametrize(
    ("page", "body"), [(p, b) for p, i, b, _ in blocks() if i == "bibtex"], ids=lambda v: v[:20]
)
def test_bibtex_agrees_with_the_citation(page, body):
    fields = dict(re.findall(r"(\w+)\s*=\s*\{(.+)\},?\s*$", body, re.M))
    citing = page_text(page).split("## Citing", 1)[1].split("```", 1)[0]
    prose = " ".join(citing.split())
    assert fields["title"].lower() in prose.lower()
    assert f"doi:{fields['doi']}" in prose and fields["year"] in prose
    for author in fields["author"].split(" and "):
        assert author.split(",")[0] in prose


def test_notebooks_listed_are_the_notebooks():
    folder = ROOT / "notebooks"
    if not folder.is_dir():
        pytest.skip("no notebooks/ in this checkout")
    listed = set(re.findall(r"`(\d\d_[a-z0-9_]+\.ipynb)`", page_text("docs/index.md")))
    assert listed == {p.name for p in folder.glob("*.ipynb")}


# ------------------------------------------------------------- the site, its links, anchors
def slug(heading: str) -> str:
    """The anchor of a Markdown heading, as MkDocs' toc extension makes it (ASCII, lower case,
    punctuation dropped, spaces as hyphens)."""
    import unicodedata

    text = re.sub(r"`([^`]*)`", r"\1", heading)
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def anchors(page: str) -> set[str]:
    prose = BLOCK.sub("", page_text(page))
    return {slug(h) for h in re.findall(r"^#{1,6}[ \t]+(.+?)[ \t]*#*$", prose, re.M)}


#: Where the code, its tests, scripts, inputs and outputs cite the docs.
CITING = ("src", "tests", "scripts", "benchmarks", "problems", "notebooks", "results")
CITED = re.compile(r"\bdocs/([\w/-]+\.md)#([\w-]+)")


def _citing_files():
    for root in CITING:
        for path in sorted((ROOT / root).rglob("*")):
            if path.suffix in (".py", ".yaml", ".yml", ".ipynb", ".md") and path.is_file():
                yield path
    yield from (ROOT / p for p in PAGES)
    yield ROOT / "CHANGELOG.md"


def test_every_cited_anchor_exists():
    cited = {}
    for path in _citing_files():
        for page, anchor in CITED.findall(path.read_text(encoding="utf-8")):
            cited.setdefault((page, anchor), path.relative_to(ROOT).as_posix())
    assert ("physics.md", "limits") in cited, "the pattern finds no citation: is it broken?"
    missing = [
        f"docs/{page}#{anchor} (cited in {where})"
        for (page, anchor), where in sorted(cited.items())
        if not (DOCS / page).is_file() or anchor not in anchors(f"docs/{page}")
    ]
    assert not missing, f"cited sections that do not exist: {missing}"


def test_nothing_cites_the_private_design_notes():
    private = "DESIGN" + ".md"  # the maintainers' notes are not in the repository
    citing = [p.relative_to(ROOT).as_posix() for p in _citing_files() if private in p.read_text()]
    assert not citing, f"{private} is cited by {citing}; cite docs/physics.md instead"


def _links(page: str) -> list[tuple[str, str]]:
    prose = BLOCK.sub("", page_text(page))
    prose = re.sub(r"`[^`\n]*`", "", prose)
    return re.findall(r"\]\(([^)\s#]*)(?:#([^)\s]*))?\)", prose)


@pytest.mark.parametrize("page", PAGES)
def test_every_relative_link_resolves(page):
    """What `mkdocs build --strict` checks on the site, here for every page and the README."""
    for target, anchor in _links(page):
        if re.match(r"[a-z]+:", target):
            continue
        path = (ROOT / page).parent / target if target else ROOT / page
        assert path.exists(), f"{page} links {target!r}: not found"
        if anchor and path.suffix == ".md":
            assert anchor in anchors(path.relative_to(ROOT).as_posix()), f"{page}: #{anchor}"


def test_the_site_lists_every_page():
    config = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    listed = set(re.findall(r":\s*([\w/-]+\.md)\s*$", config, re.M))
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")}
    assert listed == pages


def test_the_readme_is_a_front_page():
    size = len(README.read_bytes())
    assert size <= README_MAX_BYTES, f"README.md has {size} bytes, at most {README_MAX_BYTES}"
    for setup in (
        "python3 -m pip install -e . && bmvsa-ocp solve problems/stiffness_sweep.yaml",
        'python3 -m pip install -e ".[test]" && python3 -m pytest',
    ):
        assert f"```bash long\n{setup}\n```" in TEXT, f"the set-up command {setup!r} changed"
    linked = {target for target, _ in _links("README.md")}
    for page in ("docs/physics.md", "docs/architecture.md", "docs/extending.md"):
        assert page in linked, f"README.md does not link {page}"


def test_ci_builds_the_site_and_checks_the_field_reference():
    ci = _ci()
    assert "mkdocs build --strict" in ci
    assert "python3 scripts/field_reference.py --check" in ci
    installed = CI_INSTALL.search(ci)
    assert installed and {"test", "docs"} <= set(installed.group(1).split(","))
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    docs = re.search(r"^docs = \[(.*?)^\]", pyproject, re.S | re.M)
    assert docs and "mkdocs-material" in docs.group(1) and "mkdocstrings" in docs.group(1)
