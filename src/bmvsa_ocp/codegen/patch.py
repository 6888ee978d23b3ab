"""One edit of the generated C: qrqp does not factorize the same KKT matrix twice in a row.

CasADi's qrqp (an active-set QP solver on a sparse QR of the full KKT matrix) factorizes at
the top of every iteration. The KKT matrix of one QP solve is a function of the QP's H and A
(fixed during the solve) and of which multipliers are zero (the active set) only
(`casadi_qrqp_kkt`); in the real-time iteration's usual QP — warm-started on the right
active set, one full step, converged — the second factorization is of the very matrix the
first one factorized. The edit keeps the zero pattern of the multipliers at the last
factorization and skips `casadi_qr` when it is unchanged: the factors are then bit for bit
those it would compute (same input, same code). The memory is forgotten at the start of
every QP solve (`casadi_qrqp_reset`) and after the singular-step branch, which overwrites
the factors with those of the transposed matrix.

The memory is a static array: one controller step at a time per process (not thread-safe;
the generated CasADi code keeps static state of its own as well).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

from bmvsa_ocp.ocp.jit import ExtraSource

#: what is replaced, each exactly once in the generated source (CasADi 3.7–3.8's qrqp)
_FACTORIZE = """  casadi_qrqp_kkt(d);
  casadi_qr(p->sp_kkt, d->nz_kkt, d->w, p->sp_v, d->nz_v, p->sp_r,
            d->nz_r, d->beta, p->prinv, p->pc);
"""
_SINGULAR = """    casadi_qr(p->sp_kkt, d->nz_kkt, d->w, p->sp_v, d->nz_v, p->sp_r, d->nz_r,
              d->beta, p->prinv, p->pc);
"""
_RESET = """int casadi_qrqp_reset(struct casadi_qrqp_data* d) {
  casadi_int i;
  const struct casadi_qrqp_prob* p = d->prob;
"""

_HELPER = """/* bmvsa-ocp (codegen/patch.py): the active set of qrqp's last factorization */
#define BMVSA_KKT_MAX {size}
static unsigned char bmvsa_kkt_zero[BMVSA_KKT_MAX];
static int bmvsa_kkt_valid = 0;
/* 1 if the KKT matrix to factorize is the one factorized last (same QP, same zero pattern
 * of the multipliers); records the pattern. */
static int bmvsa_kkt_same(const struct casadi_qrqp_data* d) {{
  casadi_int i, n = d->prob->qp->nz;
  int same = bmvsa_kkt_valid;
  unsigned char z;
  if (n > BMVSA_KKT_MAX) return 0;
  for (i = 0; i < n; ++i) {{
    z = d->lam[i] == 0;
    if (z != bmvsa_kkt_zero[i]) {{
      same = 0;
      bmvsa_kkt_zero[i] = z;
    }}
  }}
  bmvsa_kkt_valid = 1;
  return same;
}}
"""


class PatchError(RuntimeError):
    """The generated source does not have the qrqp code this edit expects."""


def _once(text: str, old: str, new: str, what: str) -> str:
    if text.count(old) != 1:
        raise PatchError(f"qrqp's {what} found {text.count(old)} times in the generated C")
    return text.replace(old, new)


def reuse_factorization(text: str, size: int) -> str:
    """The generated C `text` with qrqp's repeated factorization skipped (module docstring);
    `size` ≥ the number of QP variables and constraints."""
    text = _once(
        text,
        _FACTORIZE,
        "  casadi_qrqp_kkt(d);\n  if (!bmvsa_kkt_same(d)) {\n"
        + "  "
        + _FACTORIZE.split("\n", 1)[1].replace("\n            ", "\n              ")
        + "  }\n",
        "factorization",
    )
    text = _once(text, _SINGULAR, _SINGULAR + "    bmvsa_kkt_valid = 0;\n", "singular step")
    text = _once(text, _RESET, _RESET + "  bmvsa_kkt_valid = 0;\n", "reset")
    # the helper before the first qrqp function that uses it (after the struct definitions)
    match = re.search(r"^int casadi_qrqp_reset\(", text, flags=re.MULTILINE)
    if match is None:
        raise PatchError("no casadi_qrqp_reset in the generated C")
    return text[: match.start()] + _HELPER.format(size=size) + text[match.start() :]


@dataclass(frozen=True)
class StepBuild:
    """How a controller's step graph becomes a library: the edit of its generated C and the
    edit's name (part of the cache key), and the hand-written translation units linked with
    it (`jit.compiled`; the `bmvsa-ocp codegen` folder writes them beside the generated
    file)."""

    edit: Callable[[str], str] | None
    edit_name: str
    sources: tuple[ExtraSource, ...] = ()


def step_build(controller) -> StepBuild:
    """The build of `controller`'s step: qrqp's reused factorization for `sqp_rti`; for
    `rti_riccati` the generated C unedited, linked with the stage QP's solver
    (`codegen.ocpqp.qp_extra_source`), which the graph calls as an external."""
    dc = controller.dc
    if controller.s.solver == "rti_riccati":
        from bmvsa_ocp.codegen import ocpqp

        dims = (dc.N, dc.nx, dc.nu, dc.n_soft)
        return StepBuild(None, "", (ocpqp.qp_extra_source(dims),))
    size = dc.n_var + dc._n_g  # qrqp's KKT matrix
    return StepBuild(partial(reuse_factorization, size=size), f"reuse_factorization({size})")
