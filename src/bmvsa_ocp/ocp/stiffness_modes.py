"""Variable against constant stiffness: the comparison the hammer and the periodic kinds are for.

Cases of one batch that differ only in `stiffness_mode` and `stiffness_level` form a group.
Each row of a group is compared with the group's best valid `constant` case (the solver's own
level, or the best of a sweep of fixed levels): for `max_velocity` the ratio of release speeds,
for `periodic` the savings in oil moved per cycle and in objective. Without a valid constant
case in its group a row gets empty cells.

A variable case contains its constant counterparts (holding the level is one thing the oil may
do), and a constant case with a free level contains those with a fixed one, so neither can do
worse; a solve that lands in a worse local optimum is solved again from the best constant
solution (`worse_than_constant`, used by the runner, with IPOPT's warm-start options so that it
stays near that point) and keeps the better of the two.
"""

from __future__ import annotations

from collections.abc import Sequence

#: Per kind: the figure that ranks the constant cases (and whether more is better), and the
#: comparison columns: name -> (metric, "ratio" (x / x_c) or "saving" (1 − x / x_c)).
COMPARISONS = {
    "max_velocity": (
        ("release_speed", True),
        {"release_speed_vs_constant": ("release_speed", "ratio")},
    ),
    "periodic": (
        ("objective", False),
        {
            "oil_saving_vs_constant": ("oil_moved", "saving"),
            "objective_saving_vs_constant": ("objective", "saving"),
        },
    ),
}
#: What does not define a group: the mode and its level.
MODE_FIELDS = ("stiffness_mode", "stiffness_level")


def _group_key(case) -> str:
    spec = case.spec.model_dump(mode="json", exclude={"batch", "name", "description", "output"})
    for key in MODE_FIELDS:
        spec["problem"].pop(key, None)
    return repr(sorted(spec.items(), key=lambda kv: kv[0]))


def _better(kind: str, a: float, b: float) -> bool:
    """Whether figure a ranks above b for this kind (`COMPARISONS`)."""
    (_, more), _ = COMPARISONS[kind]
    return a > b if more else a < b


def improves(kind: str, new, old) -> bool:
    """Whether result `new` is a valid one that ranks above `old` (or `old` is not valid)."""
    (metric, _), _ = COMPARISONS[kind]
    return new.valid and (not old.valid or _better(kind, new.metrics[metric], old.metrics[metric]))


def _best_constant(results: Sequence, cases: Sequence) -> dict:
    """The best valid constant result of each group, by group key."""
    best: dict[str, object] = {}
    for res, case in zip(results, cases, strict=True):
        kind = case.ocp.kind
        if kind.kind not in COMPARISONS or kind.stiffness_mode != "constant" or not res.valid:
            continue
        (metric, _), _ = COMPARISONS[kind.kind]
        key = _group_key(case)
        old = best.get(key)
        if old is None or _better(kind.kind, res.metrics[metric], old.metrics[metric]):
            best[key] = res
    return best


def worse_than_constant(results: Sequence, cases: Sequence) -> list[tuple[int, object]]:
    """(index, best constant result) of every case whose problem contains its group's best
    constant case (a variable one, or a constant one with a free level) and that ranks below
    it: a local optimum, to be solved again from that solution."""
    best = _best_constant(results, cases)
    out = []
    for i, (res, case) in enumerate(zip(results, cases, strict=True)):
        kind = case.ocp.kind
        if kind.kind not in COMPARISONS or kind.stiffness_level is not None:
            continue
        ref = best.get(_group_key(case))
        (metric, _), _ = COMPARISONS[kind.kind]
        if ref is not None and (
            not res.valid or _better(kind.kind, ref.metrics[metric], res.metrics[metric])
        ):
            out.append((i, ref))
    return out


def compare_modes(results: Sequence, cases: Sequence) -> list[dict]:
    """Per result, the comparison columns of its kind (`COMPARISONS`; {} for other kinds)."""
    best = _best_constant(results, cases)
    out = []
    for res, case in zip(results, cases, strict=True):
        kind = case.ocp.kind.kind
        if kind not in COMPARISONS:
            out.append({})
            continue
        ref = best.get(_group_key(case))
        row = {"constant_reference": None if ref is None else ref.name}
        for column, (metric, how) in COMPARISONS[kind][1].items():
            if ref is None or not res.valid or ref.metrics[metric] == 0:
                row[column] = None
                continue
            ratio = res.metrics[metric] / ref.metrics[metric]
            row[column] = ratio if how == "ratio" else 1.0 - ratio
        out.append(row)
    return out
