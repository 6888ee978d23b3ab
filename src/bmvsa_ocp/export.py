"""Reference tables in and out (docs/outputs.md#trajectory-tables), written atomically.

A case directory is assembled in a hidden temporary sibling and renamed into place only when
every file is complete, so an interrupted run leaves either the previous complete case or
none — never a table without its metadata. Single files (summary.csv) go through a temporary
file and `os.replace`.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_file(path: Path, mode: str = "w") -> Iterator[io.TextIOBase]:
    """Open a temporary file beside `path`; on success rename it over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the file normal permissions
    try:
        with os.fdopen(fd, mode, encoding="utf-8", newline="") as handle:
            yield handle
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_directory(path: Path) -> Iterator[Path]:
    """Yield an empty temporary directory; on success it replaces `path` as a whole."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        yield tmp
        old = None
        if path.exists():
            old = path.with_name(f".{path.name}.old-{os.getpid()}")
            os.replace(path, old)
        os.replace(tmp, path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def save_figure(fig, path: Path, dpi: int = 80) -> None:
    """A matplotlib Figure written to `path` as PNG atomically, through a temporary file of a
    unique name beside it (two runs writing the same folder never share a temporary)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, format="png")
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def json_safe(value):
    """Numbers, arrays and nested containers as JSON values (non-finite floats → null)."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_table(handle, table: dict[str, np.ndarray]) -> None:
    """CSV with a header row and one row per time point, 12 significant digits."""
    names = list(table)
    data = np.column_stack([np.asarray(table[n], dtype=float) for n in names])
    writer = csv.writer(handle, lineterminator="\n")
    writer.writerow(names)
    for row in data:
        writer.writerow([f"{v:.12g}" for v in row])


def read_table(path: Path) -> dict[str, np.ndarray]:
    """A trajectory table back as a dict of columns."""
    with open(path, encoding="utf-8", newline="") as handle:
        rows = list(csv.reader(handle))
    names, values = rows[0], np.array(rows[1:], dtype=float)
    return {n: values[:, i] for i, n in enumerate(names)}


def write_json(handle, data: dict) -> None:
    """Pretty-printed JSON of `data`, made JSON-safe (arrays as lists, non-finite as null)."""
    json.dump(json_safe(data), handle, indent=2, sort_keys=False)
    handle.write("\n")


def write_summary(path: Path, rows: list[dict]) -> None:
    """One row per case; columns are the union of the rows' keys in first-seen order."""
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    with atomic_file(path) as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(row.get(k)) for k in columns})


def _cell(value):
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list | tuple):
        return ";".join(str(v) for v in value)
    return "" if value is None else value
