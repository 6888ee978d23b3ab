"""The C interior-point solver for the NMPC's OCP-structured QP (``codegen/c/ocpqp.c``) as a
CasADi external function, and a CasADi reference for it.

The QP (N stages, nx states, nu inputs, ng soft rows; see ``c/ocpqp.h``)::

    min  sum_k 1/2 x'Q x + u'S x + 1/2 u'R u + q'x + r'u + rho's (+ 1/2 eps s's)  + terminal
    s.t. x_0 = x0,  x_{k+1} = A x + B u + b,  lbu <= u <= ubu,
         lg - s <= C x + D u <= ug + s,  s >= 0.

`build_external` compiles the solver with its CasADi wrapper once per machine (cached under
`bmvsa_ocp.ocp.jit.cache_directory`) and loads it with ``casadi.external``; `reference_solve`
solves the same QP with ProxQP or qpOASES on its sparse form (explicit slacks), for the tests.

The library holds the CasADi entry ``NAME`` (sizes fixed at compile time, the fast path) and
the plain C API of ``c/ocpqp.h`` (``bmvsa_ocpqp_solve``, run-time sizes). Embedding the
external in a code-generated CasADi graph: the generated C declares and calls ``NAME``,
``NAME_checkout``, ``NAME_release``, ``NAME_incref``, ``NAME_decref`` (and bakes in the
work size ``NAME_work`` reported when it was generated); compile it together with
``c/ocpqp_casadi.c`` (which includes ``ocpqp_impl.h`` and ``ocpqp.h``) and the same
``-DBMVSA_QP_NAME=... -DBMVSA_QP_N=... -DBMVSA_QP_NX=... -DBMVSA_QP_NU=... -DBMVSA_QP_NG=...``.
Data are dicts of 1-D arrays named as the external's inputs (`INPUTS`), each stage's block
flattened column-major, blocks one after the other.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from bmvsa_ocp.ocp.jit import ExtraSource, cache_directory

#: the C sources: API header, plain (run-time sizes) solver, CasADi wrapper (fixed sizes),
#: the solver body both include
C_DIR = Path(__file__).resolve().parent / "c"
SOURCES = (
    C_DIR / "ocpqp.h",
    C_DIR / "ocpqp.c",
    C_DIR / "ocpqp_casadi.c",
    C_DIR / "ocpqp_impl.h",
)
#: the external's inputs and outputs, in order
#: (lam0, lam: the inequalities' multipliers, per stage u >= lbu, u <= ubu, the soft rows'
#: lower and upper sides, s >= 0 — `multiplier_rows`; a zero lam0 is the cold start)
INPUTS = (
    *("A", "B", "b", "Q", "S", "R", "q", "r", "C", "D"),
    *("lg", "ug", "rho", "lbu", "ubu", "x0", "lam0"),
)
OUTPUTS = ("u", "x", "s", "stats", "lam")
#: how the solver is compiled wherever it is (its external, the compiled step, the default of
#: the codegen folder's Makefile): -O2 with the loop vectoriser, for the machine it runs on
#: (`arch_flags`). Measured on the paper log's C replay: 195 µs median against 255 µs at
#: plain -O2 (benchmarks/README.md).
OPT_FLAGS = ("-O2", "-ftree-vectorize")
CFLAGS = ("-fPIC", "-shared", "-std=c99")
#: a bound at least this large in magnitude (or non-finite) is absent
BIG_BOUND = 1e19


def input_sizes(N: int, nx: int, nu: int, ng: int) -> dict[str, int]:
    """The length of each input vector of the external for these sizes."""
    return {
        "A": nx * nx * N,
        "B": nx * nu * N,
        "b": nx * N,
        "Q": nx * nx * (N + 1),
        "S": nu * nx * N,
        "R": nu * nu * N,
        "q": nx * (N + 1),
        "r": nu * N,
        "C": ng * nx * N,
        "D": ng * nu * N,
        "lg": ng * N,
        "ug": ng * N,
        "rho": ng * N,
        "lbu": nu * N,
        "ubu": nu * N,
        "x0": nx,
        "lam0": multiplier_rows(nu, ng) * N,
    }


def multiplier_rows(nu: int, ng: int) -> int:
    """The solver's inequalities per stage: both bounds of each flow, both sides of each soft
    row and its slack's sign."""
    return 2 * nu + 3 * ng


def _defines(N: int, nx: int, nu: int, ng: int, name: str, options: dict) -> list[str]:
    flags = [
        f"-DBMVSA_QP_NAME={name}",
        f"-DBMVSA_QP_N={N}",
        f"-DBMVSA_QP_NX={nx}",
        f"-DBMVSA_QP_NU={nu}",
        f"-DBMVSA_QP_NG={ng}",
    ]
    for key, value in sorted(options.items()):
        flags.append(f"-DBMVSA_OCPQP_{key.upper()}={value!r}")
    return flags


@functools.cache
def _native_targets() -> str | None:
    """gcc's report of the target switches ``-march=native`` turns on here (None without gcc
    or if it does not take the flag)."""
    if shutil.which("gcc") is None:
        return None
    probe = subprocess.run(
        ["gcc", "-march=native", "-Q", "--help=target"], capture_output=True, text=True
    )
    return probe.stdout if probe.returncode == 0 else None


def arch_flags() -> tuple[str, ...]:
    """``("-march=native",)`` if gcc takes it here (the kernels then use the machine's vector
    units: AVX2/FMA or AVX-512 where there are), else nothing."""
    return ("-march=native",) if _native_targets() is not None else ()


def native_arch() -> str:
    """What ``-march=native`` means on this machine (gcc's resolved -march and the target
    switches it turns on), for the cache keys of what is compiled with `arch_flags`: a cache
    shared by two kinds of processor keeps one library per kind."""
    report = _native_targets()
    if report is None:
        return ""
    enabled = [line.split()[0] for line in report.splitlines() if "[enabled]" in line]
    march = [line.split()[-1] for line in report.splitlines() if "-march=" in line]
    return hashlib.sha256(" ".join(march[:1] + enabled).encode()).hexdigest()[:16]


def compile_flags() -> list[str]:
    """The solver's optimisation and architecture flags (`OPT_FLAGS`, `arch_flags`)."""
    return [*OPT_FLAGS, *arch_flags()]


def build_library(N: int, nx: int, nu: int, ng: int, name: str = "bmvsa_ocpqp", **options) -> Path:
    """Compile solver + wrapper into a shared library in the cache (if not there yet) and
    return its path. `options` become compile-time settings, e.g. ``max_iter=1``, ``tol=1e-8``,
    ``eps=1e-6`` (-DBMVSA_OCPQP_MAX_ITER=1, ...). The file name is a hash of the sources, the
    sizes and the flags, so an edit of the sources gives a new library."""
    if shutil.which("gcc") is None:
        raise RuntimeError("gcc is needed to build the OCP-QP external")
    flags = [*compile_flags(), *CFLAGS, *_defines(N, nx, nu, ng, name, options)]
    digest = hashlib.sha256()
    for path in SOURCES:
        digest.update(path.read_bytes())
    digest.update(" ".join([*flags, native_arch()]).encode())
    folder = cache_directory() / "ocpqp"
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{name}_{digest.hexdigest()[:16]}.so"
    if target.exists():
        return target
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=folder)
    os.close(fd)
    try:
        cmd = ["gcc", *flags, str(SOURCES[2]), str(SOURCES[1]), "-lm", "-o", tmp]
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def build_external(
    N: int, nx: int, nu: int, ng: int, name: str = "bmvsa_ocpqp", **options
) -> ca.Function:
    """The solver as a CasADi Function (``casadi.external`` of `build_library`'s library):
    inputs `INPUTS`, outputs u, x, s, stats = [status, iterations, residual], lam."""
    return ca.external(name, str(build_library(N, nx, nu, ng, name, **options)))


def _present(v: float) -> bool:
    return bool(np.isfinite(v) and abs(v) < BIG_BOUND)


def _blocks(data: dict, key: str, k: int, rows: int, cols: int) -> np.ndarray:
    n = rows * cols
    return np.asarray(data[key], dtype=float)[k * n : (k + 1) * n].reshape((rows, cols), order="F")


def sizes_of(data: dict) -> tuple[int, int, int, int]:
    """(N, nx, nu, ng) of a QP data dict."""
    nx = len(data["x0"])
    N = len(data["b"]) // nx
    nu = len(data["r"]) // N
    ng = len(data["rho"]) // N
    return N, nx, nu, ng


def sparse_form(data: dict, eps: float = 0.0) -> dict:
    """The QP as one sparse QP in z = (x_1..x_N, u_0..u_{N-1}, s_0..s_{N-1}):
    min 1/2 z'H z + g'z  s.t. lba <= A z <= uba, lbx <= z <= ubx (dense numpy arrays, absent
    bounds as +-inf), plus the constant `c0` of the objective (from x_0's terms) and index
    slices of x, u, s in z."""
    N, nx, nu, ng = sizes_of(data)
    x0 = np.asarray(data["x0"], dtype=float)
    ix = lambda k: slice((k - 1) * nx, k * nx)  # noqa: E731 (x_k, k >= 1)
    nX = N * nx
    iu = lambda k: slice(nX + k * nu, nX + (k + 1) * nu)  # noqa: E731
    nU = N * nu
    isl = lambda k: slice(nX + nU + k * ng, nX + nU + (k + 1) * ng)  # noqa: E731
    nz = nX + nU + N * ng
    H = np.zeros((nz, nz))
    g = np.zeros(nz)
    c0 = 0.0
    rows, lba, uba = [], [], []
    lbx = np.full(nz, -np.inf)
    ubx = np.full(nz, np.inf)
    q = np.asarray(data["q"], dtype=float)
    r = np.asarray(data["r"], dtype=float)
    rho = np.asarray(data["rho"], dtype=float)
    for k in range(N + 1):
        Qk = _blocks(data, "Q", k, nx, nx)
        qk = q[k * nx : (k + 1) * nx]
        if k == 0:
            c0 += 0.5 * x0 @ Qk @ x0 + qk @ x0
        else:
            H[ix(k), ix(k)] += Qk
            g[ix(k)] += qk
    for k in range(N):
        Ak, Bk = _blocks(data, "A", k, nx, nx), _blocks(data, "B", k, nx, nu)
        Sk, Rk = _blocks(data, "S", k, nu, nx), _blocks(data, "R", k, nu, nu)
        Ck, Dk = _blocks(data, "C", k, ng, nx), _blocks(data, "D", k, ng, nu)
        bk = np.asarray(data["b"], dtype=float)[k * nx : (k + 1) * nx]
        H[iu(k), iu(k)] += Rk
        g[iu(k)] += r[k * nu : (k + 1) * nu]
        H[isl(k), isl(k)] += eps * np.eye(ng)
        g[isl(k)] += rho[k * ng : (k + 1) * ng]
        if k == 0:
            g[iu(0)] += Sk @ x0
        else:
            H[iu(k), ix(k)] += Sk
            H[ix(k), iu(k)] += Sk.T
        # dynamics: x_{k+1} - A x_k - B u_k = b (+ A x0 at k = 0)
        row = np.zeros((nx, nz))
        row[:, ix(k + 1)] = np.eye(nx)
        row[:, iu(k)] = -Bk
        rhs = bk.copy()
        if k == 0:
            rhs += Ak @ x0
        else:
            row[:, ix(k)] = -Ak
        rows.append(row)
        lba.append(rhs)
        uba.append(rhs)
        # soft rows: C x + D u + s >= lg and C x + D u - s <= ug
        off = Ck @ x0 if k == 0 else np.zeros(ng)
        for j in range(ng):
            lo = data["lg"][k * ng + j]
            hi = data["ug"][k * ng + j]
            for sign, bound in ((1.0, lo), (-1.0, hi)):
                if not _present(bound):
                    continue
                row = np.zeros((1, nz))
                if k > 0:
                    row[0, ix(k)] = Ck[j]
                row[0, iu(k)] = Dk[j]
                row[0, isl(k).start + j] = sign
                rows.append(row)
                if sign > 0:
                    lba.append([bound - off[j]])
                    uba.append([np.inf])
                else:
                    lba.append([-np.inf])
                    uba.append([bound - off[j]])
        lbx[isl(k)] = 0.0
        for i in range(nu):
            lo, hi = data["lbu"][k * nu + i], data["ubu"][k * nu + i]
            if _present(lo):
                lbx[iu(k).start + i] = lo
            if _present(hi):
                ubx[iu(k).start + i] = hi
    return {
        "H": H,
        "g": g,
        "A": np.vstack(rows),
        "lba": np.concatenate([np.ravel(v) for v in lba]),
        "uba": np.concatenate([np.ravel(v) for v in uba]),
        "lbx": lbx,
        "ubx": ubx,
        "c0": c0,
        "slices": (slice(0, nX), slice(nX, nX + nU), slice(nX + nU, nz)),
    }


def objective(data: dict, u: np.ndarray, x: np.ndarray, s: np.ndarray, eps: float = 0.0) -> float:
    """The QP's cost at (u, x, s) (x including x_0), x_0's terms included."""
    N, nx, nu, ng = sizes_of(data)
    q, r, rho = (np.asarray(data[k], dtype=float) for k in ("q", "r", "rho"))
    total = 0.0
    for k in range(N + 1):
        xk = x[k * nx : (k + 1) * nx]
        total += 0.5 * xk @ _blocks(data, "Q", k, nx, nx) @ xk + q[k * nx : (k + 1) * nx] @ xk
        if k == N:
            break
        uk, sk = u[k * nu : (k + 1) * nu], s[k * ng : (k + 1) * ng]
        total += (
            uk @ _blocks(data, "S", k, nu, nx) @ xk + 0.5 * uk @ _blocks(data, "R", k, nu, nu) @ uk
        )
        total += r[k * nu : (k + 1) * nu] @ uk + rho[k * ng : (k + 1) * ng] @ sk
        total += 0.5 * eps * sk @ sk
    return float(total)


def reference_solve(data: dict, eps: float = 0.0, solver: str = "proxqp") -> dict:
    """Solve the QP with a CasADi conic on `sparse_form`: ProxQP (augmented Lagrangian, an
    independent method) at 1e-12 absolute tolerance by default, or ``"qpoases"`` (active
    set, exact up to rounding; ~1 s at the real sizes). Returns u, x (with x_0), s and the
    objective (x_0's terms included)."""
    sf = sparse_form(data, eps)
    H = ca.sparsify(ca.DM(sf["H"]))
    A = ca.sparsify(ca.DM(sf["A"]))
    if solver == "proxqp":
        opts = {"proxqp": {"eps_abs": 1e-12, "eps_rel": 0.0, "max_iter": 100000}}
    elif solver == "qpoases":
        opts = {"printLevel": "none", "sparse": True}
    else:
        opts = {}
    opts["error_on_fail"] = True
    qp = ca.conic("ref", solver, {"h": H.sparsity(), "a": A.sparsity()}, opts)
    sol = qp(h=H, g=sf["g"], a=A, lba=sf["lba"], uba=sf["uba"], lbx=sf["lbx"], ubx=sf["ubx"])
    z = np.asarray(sol["x"]).ravel()
    sx, su, ss = sf["slices"]
    x = np.concatenate([np.asarray(data["x0"], dtype=float), z[sx]])
    return {"u": z[su], "x": x, "s": z[ss], "objective": float(sol["cost"]) + sf["c0"]}


def call(f: ca.Function, data: dict) -> dict:
    """Evaluate the external (or any Function with its inputs) on a data dict; numpy out."""
    # an input the dict lacks is zero (CasADi's default): a lam0 left out is the cold start
    res = f(**{k: ca.DM(np.asarray(data[k], dtype=float)) for k in INPUTS if k in data})
    return {k: np.asarray(res[k]).ravel() for k in OUTPUTS}


def random_qp(
    N: int = 20,
    nx: int = 6,
    nu: int = 4,
    ng: int = 8,
    seed: int = 0,
    u_bound: float | None = 0.5,
    g_bound: float | None = 0.5,
    r_scale: float = 1.0,
) -> dict:
    """A random QP of the given sizes with a convex cost, stable-ish dynamics, input bounds
    +-`u_bound` and soft rows |C x + D u| <= `g_bound` (None: absent), so that for the
    default values some bounds and soft rows are active. `r_scale` scales R (e.g. 1e-7)."""
    rng = np.random.default_rng(seed)
    A, B, b, Q, S, R, C, D = [], [], [], [], [], [], [], []
    for _k in range(N):
        Ak = np.eye(nx) + 0.1 * rng.standard_normal((nx, nx))
        A.append(Ak.ravel(order="F"))
        B.append((0.5 * rng.standard_normal((nx, nu))).ravel(order="F"))
        b.append(0.1 * rng.standard_normal(nx))
        M = rng.standard_normal((nx + nu, nx + nu))
        H = M @ M.T / (nx + nu) + 0.1 * np.eye(nx + nu)
        Q.append(H[:nx, :nx].ravel(order="F"))
        S.append(H[nx:, :nx].ravel(order="F"))
        Rk = H[nx:, nx:]
        if r_scale != 1.0:
            # keep the stage Hessian PSD: scale the u-part and its coupling alike
            S[-1] = (np.sqrt(r_scale) * H[nx:, :nx]).ravel(order="F")
            Rk = r_scale * Rk
        R.append(Rk.ravel(order="F"))
        C.append(rng.standard_normal((ng, nx)).ravel(order="F"))
        D.append(rng.standard_normal((ng, nu)).ravel(order="F"))
    M = rng.standard_normal((nx, nx))
    Q.append((M @ M.T / nx + 0.1 * np.eye(nx)).ravel(order="F"))
    inf = np.inf
    ub = inf if u_bound is None else u_bound
    gb = inf if g_bound is None else g_bound
    return {
        "A": np.concatenate(A),
        "B": np.concatenate(B),
        "b": np.concatenate(b),
        "Q": np.concatenate(Q),
        "S": np.concatenate(S),
        "R": np.concatenate(R),
        "q": rng.standard_normal(nx * (N + 1)),
        "r": rng.standard_normal(nu * N),
        "C": np.concatenate(C),
        "D": np.concatenate(D),
        "lg": np.full(ng * N, -gb),
        "ug": np.full(ng * N, gb),
        "rho": 1.0 + rng.random(ng * N),
        "lbu": np.full(nu * N, -ub),
        "ubu": np.full(nu * N, ub),
        "x0": 2.0 * rng.standard_normal(nx),
        "lam0": np.zeros(multiplier_rows(nu, ng) * N),  # the cold start
    }


def _inlined(path: Path, done: set[str]) -> str:
    """The text of `path` with its local `#include "…"` lines replaced by the included files'
    text (each file once; the headers have guards anyway)."""
    done.add(path.name)

    def include(match: re.Match) -> str:
        name = match.group(1)
        return "" if name in done else _inlined(C_DIR / name, done)

    return re.sub(r'^#include "([^"]+)"[^\n]*$', include, path.read_text(), flags=re.MULTILINE)


def qp_source(dims: tuple[int, int, int, int], name: str = "bmvsa_ocpqp") -> str:
    """The solver as one self-contained C translation unit: the external's wrapper
    (ocpqp_casadi.c, its local includes inlined) with its sizes and name as macros. Generated
    C that calls the solver as the external `name` (a step graph with `build_external`'s
    Function in it) is linked with it (`qp_extra_source` for `jit.compiled`, the
    `bmvsa-ocp codegen` folder's ``bmvsa_ocpqp.c``), each compiled at its own flags."""
    N, nx, nu, ng = dims
    defines = [
        "/* bmvsa-ocp: the stage QP's solver (codegen/c), for the generated step */",
        f"#define BMVSA_QP_NAME {name}",
        f"#define BMVSA_QP_N {N}",
        f"#define BMVSA_QP_NX {nx}",
        f"#define BMVSA_QP_NU {nu}",
        f"#define BMVSA_QP_NG {ng}",
        # a QP that did not converge fails the step (its return code): the compiled step is
        # then redone by the Python path, and `bmvsa_nmpc_step` returns nonzero, valves closed
        "#define BMVSA_QP_FAIL_RETURN 1",
    ]
    return "\n".join([*defines, _inlined(C_DIR / "ocpqp_casadi.c", set())]) + "\n"


def qp_extra_source(dims: tuple[int, int, int, int]) -> ExtraSource:
    """`qp_source` as a translation unit of a compiled library (`jit.compiled`), at the
    external's flags (`compile_flags`: the same machine code as the Python path's solver, so
    the compiled and the Python step agree), keyed by this machine's `native_arch`."""
    return ExtraSource("bmvsa_ocpqp.c", qp_source(dims), tuple(compile_flags()), native_arch())
