"""cases.png: a file's cases × its controllers at a glance (time outside the limits, tracking,
step time), for files with cases such as problems/robustness_matrix.yaml.

Case names of the form `<row>_<column>` (e.g. `top_stress`: design, scenario type) are laid
out as a grid, one panel per controller; other names as one column.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _grid(names: list[str]) -> tuple[list[str], list[str], dict]:
    """Row labels, column labels and {case: (row, column)} of the layout."""
    parts = [n.split("_", 1) for n in names]
    if all(len(p) == 2 for p in parts):
        rows = list(dict.fromkeys(p[0] for p in parts))
        cols = list(dict.fromkeys(p[1] for p in parts))
        return (
            rows,
            cols,
            {n: (rows.index(p[0]), cols.index(p[1])) for n, p in zip(names, parts, strict=True)},
        )
    return names, [""], {n: (i, 0) for i, n in enumerate(names)}


def _cell_text(row: dict) -> str:
    def num(key, scale=1.0):
        value = row.get(key)
        return "—" if value is None else f"{scale * float(value):.2g}"

    p99 = num("step_p99", 1e3)
    dt = num("sample_time", 1e3)
    return (
        f"out {num('time_outside_total')} s\nθ_eq {num('theta_eq_rms_error')} rad\n"
        f"K {num('stiffness_rms_error')} N m/rad\np99 {p99}/{dt} ms"
    )


def plot_case_matrix(rows: list[dict], path: Path) -> None:
    """One panel per controller: each case's cell coloured by its time outside the limits
    (flow commands excepted, `time_outside_total`), annotated with θ_eq and K RMS errors and
    the p99 step time against the sample time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    cases = list(dict.fromkeys(r["scenario"] for r in rows))
    labels_r, labels_c, where = _grid(cases)
    # the colour scale saturates at a quarter of the longest run
    vmax = max(0.25 * max(float(r["log_ends_at"]) for r in rows), 1e-9)
    fig, axes = plt.subplots(
        1,
        len(controllers),
        figsize=(2.6 * len(labels_c) * len(controllers) + 1.5, 1.3 * len(labels_r) + 1.4),
        squeeze=False,
    )
    for ax, name in zip(axes[0], controllers, strict=True):
        grid = np.full((len(labels_r), len(labels_c)), np.nan)
        for r in rows:
            if r["controller"] == name:
                i, j = where[r["scenario"]]
                grid[i, j] = float(r["time_outside_total"])
                stopped = r.get("cable_slack_at") is not None
                text = _cell_text(r) + ("\n(stopped)" if stopped else "")
                dark = grid[i, j] > 0.5 * vmax
                colour = "white" if dark else "black"
                ax.text(j, i, text, ha="center", va="center", fontsize=7, color=colour)
        image = ax.imshow(grid, cmap="Reds", vmin=0.0, vmax=vmax)
        ax.set_xticks(range(len(labels_c)), labels_c)
        ax.set_yticks(range(len(labels_r)), labels_r)
        ax.set_title(name)
    fig.colorbar(image, ax=axes[0].tolist(), label="time outside limits [s]", shrink=0.8)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
