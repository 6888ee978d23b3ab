"""README.md is executed: every code block runs (or is checked) here, and its references — the
input-file fields, the table columns, the CLI, the layout — are checked against the code.

How each block is exercised, by its info string:
- `python`: run in a subprocess, in a temporary copy of problems/ and scripts/ (so nothing is
  written into the repository); it must exit 0.
- `bash`: every command runs in that temporary copy and must exit 0. `bmvsa-ocp ARGS` runs as
  `python -m bmvsa_ocp.cli ARGS`; `python3 scripts/X.py` runs the copy's script. The set-up
  commands are CI's own: `python3 -m pip install ...` and `python3 -m pytest` are checked to be
  what `.ci/run` runs (which installs into a fresh environment and runs this suite).
- `bash long`: the same, but on shrunk copies of the files named (one case of a batch, one
  design of a study, 0.05 s of a closed-loop scenario), and scripts with `--dry-run`: the same
  command lines and code paths in seconds (the full runs are tests/test_sweep.py,
  tests/test_results_drift.py and scripts/regenerate_results.py).
- `yaml`: written into the copy's problems/ and validated with `bmvsa-ocp validate`.
- `text cli`: the synopsis lists every verb and option of the parser, and nothing else.
- `text layout`: every path exists and every module of the package is listed.
- `bibtex`: agrees with the citation above it.
Any other info string fails: a new kind of block needs a rule here.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from bmvsa_ocp import cli
from bmvsa_ocp.models.joint import joint_model
from bmvsa_ocp.ocp.result import column_units

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TEXT = README.read_text(encoding="utf-8")
BLOCK = re.compile(r"^```([^\n]*)\n(.*?)^```[ \t]*$", re.S | re.M)
RULES = ("python", "bash", "bash long", "yaml", "text cli", "text layout", "bibtex")


def blocks() -> list[tuple[str, str, int]]:
    """(info string, body, line number) of every fenced block."""
    return [
        (m.group(1).strip(), m.group(2), TEXT.count("\n", 0, m.start()) + 1)
        for m in BLOCK.finditer(TEXT)
    ]


def blocks_of(*infos: str) -> list:
    """pytest parameters for the blocks with these info strings; `long` ones are `slow`."""
    return [
        pytest.param(
            body,
            info,
            id=f"line{line}",
            marks=[pytest.mark.slow] if info.endswith(" long") else [],
        )
        for info, body, line in blocks()
        if info in infos
    ]


def load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_block_has_a_rule():
    infos = [info for info, _, _ in blocks()]
    assert infos, "no code blocks found"
    unknown = sorted({i for i in infos if i not in RULES})
    assert not unknown, f"blocks without a rule in tests/test_readme.py: {unknown}"


# ------------------------------------------------------------------------- running blocks
@pytest.fixture
def workdir(tmp_path) -> Path:
    """A scratch copy of the inputs; commands write their results/ here."""
    for name in ("problems", "scripts"):
        shutil.copytree(ROOT / name, tmp_path / name)
    return tmp_path


def _env() -> dict:
    path = os.pathsep.join(filter(None, [str(ROOT / "src"), os.environ.get("PYTHONPATH")]))
    return {**os.environ, "PYTHONPATH": path, "MPLBACKEND": "Agg"}


def _run(argv: list[str], cwd: Path, what: str) -> None:
    proc = subprocess.run(argv, cwd=cwd, env=_env(), capture_output=True, text=True, check=False)
    assert proc.returncode == 0, (
        f"README command failed ({proc.returncode}): {what}\n{proc.stdout[-2000:]}\n"
        f"{proc.stderr[-3000:]}"
    )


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
        for case in doc.get("cases", []):
            if "scenario.duration" in case.get("set", {}):
                case["set"]["scenario.duration"] = 0.05
    if "designs" in doc:
        doc["designs"]["sweep"] = {k: v[:1] for k, v in doc["designs"]["sweep"].items()}
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")


def _ci_runs(fragment: str) -> None:
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert fragment in ci, f"the README's set-up step {fragment!r} is not what .ci/run runs"


def check_install(args: list[str]) -> None:
    """`pip install -e .[extras]` of this repository: the extras exist, and CI installs the
    package the same way (editable, with the test extras) before running the suite."""
    assert args[0] == "-e" and len(args) == 2, args
    target = re.fullmatch(r"\.(?:\[([a-z,]+)\])?", args[1])
    assert target, f"expected an install of the repository itself, got {args[1]!r}"
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")  # (tomllib: 3.11+)
    assert 'bmvsa-ocp = "bmvsa_ocp.cli:main"' in pyproject
    extras = pyproject.split("[project.optional-dependencies]", 1)[1].split("\n[", 1)[0]
    for extra in (target.group(1) or "").split(","):
        assert not extra or re.search(rf"^{extra} = \[", extras, re.M), extra
    _ci_runs('python3 -m pip install --quiet -e ".[test]"')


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
        pytest.fail(f"no rule to run README command {line!r}")


def commands(body: str) -> list[list[str]]:
    out = []
    for line in body.splitlines():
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


@pytest.mark.parametrize(("body", "info"), blocks_of("python"))
def test_python_block(body, info, workdir):
    _run([sys.executable, "-c", body], workdir, body.splitlines()[0])


@pytest.mark.parametrize(("body", "info"), blocks_of("yaml"))
def test_yaml_block_is_a_valid_input_file(body, info, workdir, capsys):
    path = workdir / "problems" / f"readme_{abs(hash(body)) % 10**8}.yaml"
    path.write_text(body, encoding="utf-8")
    assert cli.main(["validate", str(path)]) == cli.EXIT_OK, capsys.readouterr().err


# ------------------------------------------------------------------ references to the code
def test_field_reference_is_the_models():
    ref = load_script("field_reference")
    generated = ref.render()
    assert generated in TEXT, (
        "README's field reference differs from the models: run "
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
    section = TEXT.split("## Output tables", 1)[1].split("`metadata.json` holds", 1)[0]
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
    for verb, options in expected.items():  # and each has a row in the options table
        for option in options if verb else ():
            assert f"| `{verb} {option}" in TEXT, f"{verb} {option} missing from the table"
        assert verb == "" or f"| `{verb} FILE` |" in TEXT, f"{verb} missing from the table"


@pytest.mark.parametrize(("body", "info"), blocks_of("text layout"))
def test_layout_exists_and_is_complete(body, info):
    paths = [line.split()[0] for line in body.splitlines() if line and not line[0].isspace()]
    for path in paths:
        assert (ROOT / path).exists(), path
    for module in sorted((ROOT / "src" / "bmvsa_ocp").rglob("*.py")):
        if module.name != "__init__.py":
            assert module.name in body, f"{module.relative_to(ROOT)} missing from the layout"


@pytest.mark.parametrize(("body", "info"), blocks_of("bibtex"))
def test_bibtex_agrees_with_the_citation(body, info):
    fields = dict(re.findall(r"(\w+)\s*=\s*\{(.+)\},?\s*$", body, re.M))
    citing = TEXT.split("## Citing", 1)[1].split("```", 1)[0]
    prose = " ".join(citing.split())
    assert fields["title"].lower() in prose.lower()
    assert f"doi:{fields['doi']}" in prose and fields["year"] in prose
    for author in fields["author"].split(" and "):
        assert author.split(",")[0] in prose


def test_notebooks_listed_are_the_notebooks():
    folder = ROOT / "notebooks"
    if not folder.is_dir():
        pytest.skip("no notebooks/ in this checkout")
    listed = set(re.findall(r"`(\d\d_[a-z0-9_]+\.ipynb)`", TEXT))
    assert listed == {p.name for p in folder.glob("*.ipynb")}
