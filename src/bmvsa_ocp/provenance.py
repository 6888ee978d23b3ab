"""Provenance keys and output folders: results are never stale, mixed or written over a
foreign folder.

A *provenance key* is a hash of everything that determines a result: the resolved
specification of the case, design or closed-loop run (every default filled in), the content of
every file it reads, and the package itself (its version and the source of every module, so
that a code change invalidates what the old code computed; CasADi's version too). Two results
with the same key were computed from the same inputs by the same code. Studies reuse a design
only when its key matches; OCP cases and closed-loop logs carry theirs in `metadata.json`.

An output folder is replaced as a whole (`export.atomic_directory`): a run writes into a hidden
sibling and swaps it in when complete, so a re-run never leaves cases of an earlier batch
beside the new ones, and an interrupted run leaves the previous folder untouched. A folder that
does not look like a bmvsa-ocp output (`is_output_folder`: none of the files every output
folder has) is not replaced unless forced.
"""

from __future__ import annotations

import hashlib
import json
from functools import cache
from pathlib import Path

from bmvsa_ocp import __version__

#: What every output folder has (solve: summary.csv; simulate: comparison.csv; study:
#: designs/ from its first design on, then summary.csv and metadata.json; codegen:
#: codegen.json).
KNOWN_OUTPUTS = ("summary.csv", "comparison.csv", "metadata.json", "designs", "codegen.json")


class OutputFolderError(RuntimeError):
    """The output folder holds something else than a bmvsa-ocp output (use --force)."""


@cache
def package_fingerprint() -> str:
    """A hash of the package version, CasADi's version and the source of every module."""
    import casadi

    digest = hashlib.sha256(f"bmvsa-ocp {__version__} casadi {casadi.__version__}".encode())
    root = Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's content."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def provenance_key(payload, files: tuple[str | Path, ...] = ()) -> str:
    """The key of a result computed from `payload` (JSON-able: the resolved specification)
    and the content of `files`, by this package (module docstring)."""
    text = json.dumps(payload, sort_keys=True, default=str)
    digest = hashlib.sha256(text.encode())
    for path in files:
        digest.update(file_digest(path).encode())
    digest.update(package_fingerprint().encode())
    return digest.hexdigest()[:20]


def is_output_folder(path: Path) -> bool:
    """Whether `path` is absent, empty, or written by bmvsa-ocp (safe to replace)."""
    path = Path(path)
    if not path.exists():
        return True
    if not path.is_dir():
        return False
    return not any(path.iterdir()) or any((path / name).exists() for name in KNOWN_OUTPUTS)


def check_output_folder(path: Path, force: bool = False) -> None:
    """Raise `OutputFolderError` unless `path` may be replaced by a new run's output."""
    if not force and not is_output_folder(path):
        raise OutputFolderError(
            f"{path} exists and does not look like a bmvsa-ocp output folder (none of "
            f"{', '.join(KNOWN_OUTPUTS)}); a run replaces its output folder as a whole: choose "
            "another --out, or pass --force to replace it"
        )
