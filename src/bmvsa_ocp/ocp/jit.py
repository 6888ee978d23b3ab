"""JIT-compiled NLP solvers, compiled once per machine and loaded from a cache afterwards.

CasADi's `jit` option generates C for the solver's derivative functions (Jacobian of the
constraints, Hessian of the Lagrangian, …) and compiles it with the system C compiler. That
pays in a real-time loop (measured in `benchmarks/nmpc_step.py`) but costs a compilation of
~15 s per solver. With ``jit_serialize: embed`` the compiled code travels inside CasADi's
serialisation of the solver, so the solver is saved once, under a key made of everything that
defines it (the NLP graph, the solver and its options, the CasADi version, the machine), and
later builds load it in milliseconds.

The cache lives in ``$BMVSA_OCP_CACHE`` (default ``~/.cache/bmvsa-ocp``), under ``jit/``.
Without a C compiler the solver is built without JIT and a warning says so.

No process-wide state is touched: objects are built in the cache's ``build/`` folder by path
(the compiler's ``directory``). CasADi (3.7) also leaves a copy of the generated C source in the
working directory; its name is unique to this process (``jit_name``) and it is removed right
after the build. Two processes building the same solver at once both compile it and both save
it atomically (the later rename wins, with identical content); a reader sees a whole file.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

log = logging.getLogger(__name__)

#: compiler flags: -O1 compiles about as fast as -O0 for these sizes and runs as fast as -O2
#: (measured, benchmarks/README.md)
JIT_FLAGS = ("-O1",)


@dataclass(frozen=True)
class ExtraSource:
    """A hand-written C translation unit linked into a compiled library beside the generated
    one (`compiled`), compiled at its own `flags`; `machine` names what the flags depend on
    beyond `_environment` (e.g. what ``-march=native`` resolves to), for the cache key."""

    file_name: str
    text: str
    flags: tuple[str, ...]
    machine: str = ""

    def key(self) -> dict:
        """What of it goes into a compiled library's cache key (its text by a hash)."""
        digest = hashlib.sha256(self.text.encode()).hexdigest()[:16]
        return {"file": self.file_name, "text": digest, "flags": self.flags, "on": self.machine}


def cache_directory() -> Path:
    """Where compiled solvers are kept: ``$BMVSA_OCP_CACHE/jit`` or ``~/.cache/bmvsa-ocp/jit``."""
    root = os.environ.get("BMVSA_OCP_CACHE") or Path.home() / ".cache" / "bmvsa-ocp"
    return Path(root) / "jit"


def compiler_available() -> bool:
    """True if the C compiler CasADi's shell JIT calls (gcc) is on the PATH."""
    return shutil.which("gcc") is not None


def _jit_name() -> str:
    """The base name of this process's generated C sources (a valid CasADi name)."""
    return f"bmvsa_jit_{os.getpid()}"


def jit_options(options: dict) -> dict:
    """`options` with CasADi's JIT switched on: shell compiler, `JIT_FLAGS`, embedded
    serialisation (so that the compiled code can be cached), objects in the cache's build
    folder (not the working directory), sources named for this process."""
    opts = dict(options)
    opts.update(
        jit=True,
        jit_name=_jit_name(),
        compiler="shell",
        jit_options={
            "flags": list(JIT_FLAGS),
            "verbose": False,
            "directory": str(_build_directory()) + os.sep,
        },
        jit_serialize="embed",
        jit_temp_suffix=True,
    )
    return opts


def _sweep(work: Path, age: float = 600.0) -> None:
    """Remove what earlier processes left in the build folder (the shared objects CasADi
    unpacks a cached solver into are not removed at exit). A process still using one keeps
    its mapping (POSIX); where a file cannot be removed it is left."""
    now = time.time()
    for leftover in work.glob("*"):
        try:
            if now - leftover.stat().st_mtime > age:
                leftover.unlink()
        except OSError:
            pass


def _build_directory() -> Path:
    return cache_directory() / "build"


@contextlib.contextmanager
def _clean_build():
    """Around a build: the build folder exists and is swept of old leftovers; afterwards the
    copy of the generated C source that CasADi leaves in the working directory (named for
    this process, `_jit_name`) is removed, so that a notebook's or a user's folder stays
    clean. Nothing process-wide (the working directory) is changed."""
    work = _build_directory()
    work.mkdir(parents=True, exist_ok=True)
    _sweep(work)
    pattern = f"{_jit_name()}*.c"
    before = set(Path.cwd().glob(pattern))
    try:
        yield
    finally:
        for stray in set(Path.cwd().glob(pattern)) - before:
            stray.unlink(missing_ok=True)


def _environment() -> dict[str, str]:
    """What every cache key holds besides the entry itself: the CasADi version and the
    machine (a compiled entry is not portable across them)."""
    return {
        "casadi": ca.__version__,
        "machine": platform.machine(),
        "system": platform.system(),
    }


def _key(name: str, solver: str, nlp: dict, opts: dict) -> str:
    opts = {k: v for k, v in opts.items() if k != "jit_name"}  # per process, not per solver
    graph = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]]).serialize()
    meta = json.dumps(
        {
            "name": name,
            "solver": solver,
            "options": opts,
            **_environment(),
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256((meta + graph).encode()).hexdigest()[:32]


#: QP plugins of sqpmethod that CasADi 3.8.2 can save but not load back ("Plugin "hpipm" does
#: not support deserialize"): a solver using one is compiled at every build, never cached
UNSERIALIZABLE_QPSOLS = ("hpipm",)


def _not_serializable(opts: dict) -> bool:
    return opts.get("qpsol") in UNSERIALIZABLE_QPSOLS


def nlpsol(name: str, solver: str, nlp: dict, opts: dict) -> ca.Function:
    """`casadi.nlpsol(name, solver, nlp, opts)`, JIT-compiled when ``opts["jit"]`` is true:
    loaded from the cache if this exact solver was compiled before, else compiled and saved.
    Without ``jit`` (or without a compiler) it is the plain CasADi call."""
    if not opts.get("jit"):
        return ca.nlpsol(name, solver, nlp, opts)
    if not compiler_available():
        log.warning("no C compiler (gcc) on the PATH: %s is built without JIT", name)
        plain = {k: v for k, v in opts.items() if not k.startswith(("jit", "compiler"))}
        return ca.nlpsol(name, solver, nlp, plain)
    path = cache_directory() / f"{name}-{_key(name, solver, nlp, opts)}.casadi"
    if path.exists() and not _not_serializable(opts):
        try:
            with _clean_build():
                return ca.Function.load(str(path))
        except RuntimeError as exc:  # a truncated or foreign file: rebuild it
            log.warning("JIT cache entry %s unreadable (%s): recompiling", path, exc)
    with _clean_build():
        function = ca.nlpsol(name, solver, nlp, opts)
    if _not_serializable(opts):
        return function  # compiled at every build: its plugin cannot be loaded back
    _save(function, path)
    return function


def _function_key(function: ca.Function, build: dict) -> str:
    """The cache key of a compiled `function`: its serialised graph (so every number that is
    a constant of it is in the key, and none that is an input), how it is built (`build`:
    compiler flags, source edit), the CasADi version and the machine."""
    meta = json.dumps(
        {
            "function": function.name(),
            "build": build,
            **_environment(),
        },
        sort_keys=True,
        default=str,
    )
    digest = hashlib.sha256(meta.encode())
    digest.update(function.serialize().encode())
    return digest.hexdigest()[:32]


def _build_options(edit_name: str, sources: Sequence[ExtraSource]) -> dict:
    options = {"compiler": "gcc", "flags": list(JIT_FLAGS), "edit": edit_name}
    if sources:
        options["sources"] = [source.key() for source in sources]
    return options


def library_path(
    function: ca.Function, edit_name: str = "", sources: Sequence[ExtraSource] = ()
) -> Path:
    """The cache entry (a shared library) of `compiled(function, …, edit_name, sources)`,
    whether it exists yet or not."""
    key = _function_key(function, _build_options(edit_name, sources))
    return cache_directory() / f"{function.name()}-{key}.so"


def compiled(
    function: ca.Function,
    edit: Callable[[str], str] | None = None,
    edit_name: str = "",
    sources: Sequence[ExtraSource] = (),
) -> ca.Function:
    """`function` compiled to machine code: its whole graph (every nested Function and
    solver) generated as C by CasADi, the source passed through `edit` (named `edit_name`
    in the key; e.g. `codegen.patch.reuse_factorization`), compiled by gcc at `JIT_FLAGS`
    and linked with the hand-written `sources` (each at its own flags; e.g. the stage QP's
    solver, which the graph calls as an external) into a shared library in the cache, and
    loaded (`casadi.external`). A library of this
    very graph and edit built before is loaded as it is; numbers that are inputs of
    `function` are not in its key, so every design of one structure shares an entry. Not
    CasADi's own JIT: that compiles the source it generated, unedited, and a library built
    from an edited source cannot be serialised into the cache (`Importer`: "Cannot
    deserialize type 'ShellCompiler'"). Raises RuntimeError without gcc."""
    if not compiler_available():
        raise RuntimeError(f"no C compiler (gcc) on the PATH to compile {function.name()}")
    path = library_path(function, edit_name, sources)
    if not path.exists():
        _build_library(function, edit, path, sources)
    return ca.external(function.name(), str(path))


def _build_library(
    function: ca.Function,
    edit: Callable[[str], str] | None,
    path: Path,
    sources: Sequence[ExtraSource] = (),
) -> None:
    """Generate, edit and compile `function`, with `sources`, into the shared library `path`
    (atomically: a concurrent reader sees no library or the whole one)."""
    work = _build_directory()
    with _clean_build():
        name = f"{_jit_name()}_{function.name()}"
        generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        generator.add(function)
        generator.generate(str(work) + os.sep)
        source = work / f"{name}.c"
        if edit is not None:
            source.write_text(edit(source.read_text()))
        files = [source]
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".so.tmp", delete=False) as tmp:
            tmp_path = Path(tmp.name)
        try:
            objects = [work / f"{name}.o"]
            files += objects
            _compile(source, objects[0], JIT_FLAGS)
            for i, extra in enumerate(sources):
                text_file = work / f"{name}_{i}_{extra.file_name}"
                text_file.write_text(extra.text)
                files += [text_file, text_file.with_suffix(".o")]
                objects.append(text_file.with_suffix(".o"))
                _compile(text_file, objects[-1], extra.flags)
            command = ["gcc", "-shared", *map(str, objects), "-o", str(tmp_path), "-lm"]
            subprocess.run(command, check=True, capture_output=True)
            tmp_path.replace(path)
        finally:
            tmp_path.unlink(missing_ok=True)
            for file in files:
                file.unlink(missing_ok=True)


def _compile(source: Path, target: Path, flags: Sequence[str]) -> None:
    """One translation unit of a compiled library into an object (position-independent)."""
    command = ["gcc", *flags, "-fPIC", "-c", str(source), "-o", str(target)]
    subprocess.run(command, check=True, capture_output=True)


def _save(function: ca.Function, path: Path) -> None:
    """`function` saved at `path` atomically (a concurrent reader sees the old or the whole
    file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".tmp", delete=False) as tmp:
        tmp_path = Path(tmp.name)
    try:
        function.save(str(tmp_path))
        tmp_path.replace(path)
    finally:
        tmp_path.unlink(missing_ok=True)
