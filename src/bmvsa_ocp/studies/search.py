"""Design search (`designs.search` of a study file): NSGA-II over continuous design ranges.

    designs:
      search:
        ranges:
          hpa_volume: {min: 1.0e-4, max: 4.0e-4}
          precharge_pressure: {min: 1.0e6, max: 4.0e6}
        objectives: {total_hpa_volume: min, cl_nmpc_theta_rms_error: min}
        population: 8
        generations: 4
        seed: 0

pymoo's NSGA-II proposes a population per generation (ask); every design is evaluated like a
sweep's (`study.evaluate_design`: static figures, the task, the closed loop), on the same
executors (serial, process pool, Dask), written to `designs/<id>.json` with its provenance
key; the objectives go back to the algorithm (tell). The proposals depend only on the seed and
on the objectives returned, so a re-run of the same study proposes the same designs and reuses
every one already evaluated under the same key: an interrupted search resumes. A design that
fails, or misses an objective, is told a penalty (`PENALTY`) so that the search moves away.
Values are rounded to `DIGITS` significant digits (readable, and equal across runs).

Outputs besides a sweep's: `summary.csv` rows in evaluation order with `generation` and
`pareto` (on the final non-dominated front of the valid designs), `front.png` (the first two
objectives, the front marked).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from bmvsa_ocp.studies.fields import DesignField

_STRICT = ConfigDict(extra="forbid", frozen=True, validate_default=True)
#: what a failed design, or one without an objective's figure, is told [objective units]
PENALTY = 1e12
#: significant digits of the proposed design values
DIGITS = 6


class SearchRange(BaseModel):
    """The bounds of one design field [its SI unit]."""

    model_config = _STRICT
    min: float = Field(gt=0, description="lower bound [the field's SI unit]")
    max: float = Field(gt=0, description="upper bound [the field's SI unit]")

    @model_validator(mode="after")
    def _ordered(self):
        if self.min >= self.max:
            raise ValueError(f"min ({self.min}) must be < max ({self.max})")
        return self


class SearchSpec(BaseModel):
    """NSGA-II over `ranges`, minimising or maximising `objectives` (summary figures)."""

    model_config = _STRICT
    ranges: dict[DesignField, SearchRange] = Field(
        min_length=1, description="design field → bounds"
    )
    objectives: dict[str, Literal["min", "max"]] = Field(
        min_length=1, description="summary figure → min or max"
    )
    population: int = Field(8, ge=2, le=500, description="designs per generation")
    generations: int = Field(4, ge=1, le=200, description="populations proposed in turn")
    seed: int = Field(0, ge=0, description="NSGA-II's random seed: equal seeds, equal designs")


def propose(x: np.ndarray, fields: list[str]) -> dict:
    """A design from one proposed point (rounded to `DIGITS` significant digits)."""
    return {k: float(f"{v:.{DIGITS}g}") for k, v in zip(fields, x, strict=True)}


def objective_values(result: dict, objectives: dict[str, str]) -> list[float]:
    """The values told to NSGA-II (which minimises): a figure, or minus it for `max`; the
    penalty for a failed design or a figure that is missing or not finite."""
    figures = result.get("figures", {}) if result.get("status") == "ok" else {}
    out = []
    for name, sense in objectives.items():
        value = figures.get(name)
        finite = isinstance(value, int | float) and np.isfinite(value)
        out.append(((1.0 if sense == "min" else -1.0) * value) if finite else PENALTY)
    return out


def non_dominated(F: np.ndarray) -> np.ndarray:
    """Mask of the rows of F (minimised) that no other row dominates."""
    F = np.asarray(F, dtype=float)
    keep = np.ones(len(F), dtype=bool)
    for i in range(len(F)):
        better = np.all(F[i] >= F, axis=1) & np.any(F[i] > F, axis=1)
        keep[i] = not better.any()
    return keep


def run_search(spec, evaluate, log) -> list[tuple[int, dict, dict]]:
    """Ask NSGA-II for each generation's designs, `evaluate(designs)` them (a list of
    results, cached and executed by the study), tell it the objectives. Returns (generation,
    design, result) of every evaluation, in order."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem

    s = spec.designs.search
    fields = list(s.ranges)
    lower = np.array([s.ranges[k].min for k in fields])
    upper = np.array([s.ranges[k].max for k in fields])
    problem = Problem(n_var=len(fields), n_obj=len(s.objectives), xl=lower, xu=upper)
    algorithm = NSGA2(pop_size=s.population)
    algorithm.setup(problem, termination=("n_gen", s.generations), seed=s.seed, verbose=False)
    history, generation = [], 0
    while algorithm.has_next():
        population = algorithm.ask()
        designs = [propose(x, fields) for x in population.get("X")]
        results = evaluate(designs)
        population.set("F", np.array([objective_values(r, s.objectives) for r in results]))
        algorithm.tell(infills=population)
        history += [(generation, d, r) for d, r in zip(designs, results, strict=True)]
        log(f"generation {generation + 1}/{s.generations}: {len(designs)} designs")
        generation += 1
    return history
