"""What every benchmark records about the machine and prints at the end (one copy)."""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from rich.console import Console


def environment() -> dict[str, Any]:
    """Versions, platform, CPU count, load average and start time of this run."""
    return {
        "python": sys.version.split()[0],
        "casadi": ca.__version__,
        "numpy": np.__version__,
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average_start": list(os.getloadavg()),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def finish(out: dict[str, Any], started: float, json_path: Path | None, console: Console) -> None:
    """Record the load average at the end and the wall time since `started`, print them, and
    write `out` as JSON to `json_path` if given."""
    env = out["environment"]
    env["load_average_end"] = list(os.getloadavg())
    env["benchmark_wall_time"] = time.perf_counter() - started
    console.print(
        f"casadi {env['casadi']}, {env['cpu_count']} CPUs, load average "
        f"{env['load_average_start'][0]:.2f} → {env['load_average_end'][0]:.2f}, "
        f"benchmark took {env['benchmark_wall_time']:.1f} s"
    )
    if json_path:
        json_path.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
        console.print(f"figures written to {json_path}")
