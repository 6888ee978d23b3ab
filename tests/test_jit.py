"""JIT-compiled solvers (ocp/jit.py): the same optimum as the plain solver, compiled once and
loaded from the cache afterwards, and a plain build without a compiler."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from bmvsa_ocp.ocp import jit
from bmvsa_ocp.ocp.collocation import CollocationScheme, DirectCollocation
from test_collocation import di_data, discrete_min_energy, rest_to_rest

pytestmark = pytest.mark.skipif(not jit.compiler_available(), reason="no C compiler")
N = 20


def solve(options: dict):
    dc = DirectCollocation(rest_to_rest(False), N, CollocationScheme("radau", 2), "ipopt", options)
    return dc, dc.solve(di_data(100.0, False), np.zeros(dc.n_var))


def test_jit_solver_reaches_the_same_optimum_and_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("BMVSA_OCP_CACHE", str(tmp_path))
    _, plain = solve({})
    _, compiled = solve({"jit": True})
    assert compiled.success and plain.success
    assert compiled.objective == pytest.approx(discrete_min_energy(N), rel=1e-9)
    np.testing.assert_allclose(compiled.primal, plain.primal, rtol=1e-9, atol=1e-12)
    entries = list((tmp_path / "jit").glob("*.casadi"))
    assert len(entries) == 1

    def no_compiling(*args, **kwargs):
        raise AssertionError("the cached solver should have been loaded, not rebuilt")

    monkeypatch.setattr(jit.ca, "nlpsol", no_compiling)
    dc, again = solve({"jit": True})  # the same NLP: loaded from the cache
    assert again.objective == compiled.objective
    assert dc.solver.name() == "ocp"
    assert list((tmp_path / "jit").glob("*.casadi")) == entries


def test_a_different_nlp_gets_its_own_entry(tmp_path, monkeypatch):
    monkeypatch.setenv("BMVSA_OCP_CACHE", str(tmp_path))
    solve({"jit": True})
    dc = DirectCollocation(
        rest_to_rest(False, 2.0), N, CollocationScheme("radau", 2), "ipopt", {"jit": True}
    )
    sol = dc.solve(di_data(100.0, False), np.zeros(dc.n_var))
    assert sol.objective == pytest.approx(2 * discrete_min_energy(N), rel=1e-9)
    assert len(list((tmp_path / "jit").glob("*.casadi"))) == 2


def test_unreadable_cache_entry_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("BMVSA_OCP_CACHE", str(tmp_path))
    solve({"jit": True})
    (entry,) = (tmp_path / "jit").glob("*.casadi")
    entry.write_bytes(b"not a casadi file")
    _, sol = solve({"jit": True})
    assert sol.objective == pytest.approx(discrete_min_energy(N), rel=1e-9)
    assert ca.Function.load(str(entry)).name() == "ocp"  # rewritten whole


def test_without_a_compiler_the_solver_is_built_plain(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("BMVSA_OCP_CACHE", str(tmp_path))
    monkeypatch.setattr(jit, "compiler_available", lambda: False)
    _, sol = solve({"jit": True})
    assert sol.objective == pytest.approx(discrete_min_energy(N), rel=1e-9)
    assert "without JIT" in caplog.text
    assert not (tmp_path / "jit").exists()


def _build_in_process(cache: str, workdir: str, queue) -> None:
    """One process: build (or load) the JIT solver in `cache` from working directory
    `workdir`, and report its optimum."""
    import os

    os.environ["BMVSA_OCP_CACHE"] = cache
    os.chdir(workdir)  # the test process's own choice of folder, before any build
    _, sol = solve({"jit": True})
    queue.put((sol.success, sol.objective))


def test_two_processes_building_the_same_solver_at_once(tmp_path):
    """Two processes compile the same solver into one cache at the same time: both get the
    optimum, the cache holds one whole entry that a third process loads, and no generated
    source is left in the processes' working directories (no os.chdir in the library)."""
    import multiprocessing as mp

    cache, work = tmp_path / "cache", tmp_path / "work"
    work.mkdir()
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [
        ctx.Process(target=_build_in_process, args=(str(cache), str(work), queue)) for _ in range(2)
    ]
    for proc in procs:
        proc.start()
    results = [queue.get(timeout=300) for _ in procs]
    for proc in procs:
        proc.join(timeout=60)
        assert proc.exitcode == 0
    entries = list((cache / "jit").glob("*.casadi"))
    assert len(entries) == 1
    third = ctx.Process(target=_build_in_process, args=(str(cache), str(work), queue))
    third.start()
    results.append(queue.get(timeout=300))
    third.join(timeout=60)
    for success, objective in results:
        assert success
        assert objective == pytest.approx(discrete_min_energy(N), rel=1e-9)
    # nothing left in the working directory (while a build runs, CasADi's copy of its C
    # source is there, named for that process; each removes its own)
    assert sorted(p.name for p in work.iterdir()) == []
    assert list((cache / "jit").glob("*.casadi")) == entries
