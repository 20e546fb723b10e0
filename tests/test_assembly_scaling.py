"""Assembly: identical to a straightforward dense assembly, linear in the number of sleepers;
recording buffers bounded in bytes; the documented maximum track (100 000 sleepers) runs."""
import dataclasses
import time

import numpy as np
import pytest
import scipy.sparse as sp

from helpers import case
from railcosim.cosim.split import SPLITS
from railcosim.integrate import newmark
from railcosim.integrate.newmark import Newmark, Record, static_equilibrium
from railcosim.io.results import open_result
from railcosim.model.assembly import assemble
from railcosim.model.build import build_system
from railcosim.runs.monolithic import run_monolithic

TINY = ("solver.t_end=0.001", "output.snapshot_times=[]")


def dense_reference(system, parts, roles):
    """M, C, K, load and labels of ``parts`` by dense outer products, in the order of the
    parts' ``order_key`` (stable sort): the documented contract, assembled naively."""
    ordered = [p for p in system.parts if p in parts]
    sizes = [system.parts[p].n for p in ordered]
    start = dict(zip(ordered, np.cumsum([0] + sizes[:-1]), strict=True))
    n = sum(system.parts[p].n for p in ordered)
    M, C, K = (np.zeros((n, n)) for _ in range(3))
    for p in ordered:
        sl = slice(start[p], start[p] + system.parts[p].n)
        for A, name in ((M, "M"), (C, "C"), (K, "K")):
            A[sl, sl] = getattr(system.parts[p], name).toarray()

    def vector(tip):
        v = np.zeros(n)
        if tip.part in start:
            for q, c in zip(tip.dofs, tip.coef, strict=True):
                v[start[tip.part] + q] += c
        return v

    own_vectors = []
    for el in system.springs:
        side = [tip.part in start for tip in (el.a, el.b)]
        outside = [tip.part is not None and tip.part not in start for tip in (el.a, el.b)]
        if not any(side):
            continue
        if any(outside):  # cut: the own tip only, held with role X
            v = vector(el.a if side[0] else el.b)
            own_vectors.append(v)
            if roles[el.group] != "X":
                continue
        else:
            v = vector(el.a) - vector(el.b)
        K += el.stiffness * np.outer(v, v)
        C += el.damping * np.outer(v, v)
    keys = np.concatenate([system.parts[p].order_key for p in ordered])
    perm = np.argsort(keys, kind="stable")
    load = np.concatenate([system.parts[p].load for p in ordered])
    labels = [lab for p in ordered for lab in system.parts[p].labels]
    return ([A[perm][:, perm] for A in (M, C, K)], load[perm], [labels[i] for i in perm],
            [v[perm] for v in own_vectors])


def assert_matches_reference(system, parts, roles):
    s = assemble(system, list(parts), roles)
    (M, C, K), load, labels, own = dense_reference(system, parts, roles)
    assert s.labels == labels
    assert np.array_equal(s.load, load)
    for got, ref in ((s.M, M), (s.C, C), (s.K, K)):
        got = got.toarray()
        assert np.max(np.abs(got - ref), initial=0.0) <= 1e-14 * np.max(np.abs(ref), initial=0.0)
    assert len(s.cut_springs) == len(own)
    for cs, v in zip(s.cut_springs, own, strict=True):
        assert np.array_equal(cs.vector, v)
    return s, (M, C, K)


@pytest.mark.parametrize("vehicle", ["wheel", "halfcar"])
def test_default_track_matches_dense_assembly_and_static_state(vehicle):
    c = case(f"vehicle.type='{vehicle}'")
    system = build_system(c)
    s, (M, C, K) = assert_matches_reference(system, list(system.parts), {})
    m = len(s.contacts)
    x, f = static_equilibrium(s, s.load, np.zeros(m), 0.0)
    ref = dataclasses.replace(s, M=sp.csr_matrix(M), C=sp.csr_matrix(C), K=sp.csr_matrix(K))
    x_ref, f_ref = static_equilibrium(ref, ref.load, np.zeros(m), 0.0)
    assert np.max(np.abs(x - x_ref)) <= 1e-14 * np.max(np.abs(x_ref))
    assert np.max(np.abs(f - f_ref)) <= 1e-14 * np.max(np.abs(f_ref))


@pytest.mark.parametrize("vehicle", ["wheel", "halfcar"])
@pytest.mark.parametrize("role", ["X", "T"])
def test_cut_subsystems_match_dense_assembly(vehicle, role):
    c = case(f"vehicle.type='{vehicle}'", "track.n_sleepers=11", "motion.reference_time=0",
             *TINY)
    system = build_system(c)
    for split in ("wheel_rail", "rail_sleeper"):
        upper, lower, group = SPLITS[split]
        for parts in (upper, lower):
            assert_matches_reference(system, parts, {group: role})
    soil = build_system(c, foundation="soil")  # ballast cut towards an outside soil part
    assert_matches_reference(soil, ("vehicle", "rail", "sleepers"), {"ballast": role})


def setup_time(n_sleepers: int, repeats: int = 3) -> float:
    """Best of ``repeats``: build + assemble + static equilibrium + Newmark factorisation, CPU
    time of this thread (s; a busy machine inflates wall times more, and the process time
    counts the spinning OpenMP threads that earlier soil tests leave)."""
    c = case(f"track.n_sleepers={n_sleepers}", *TINY)
    best = np.inf
    for _ in range(repeats):
        t0 = time.thread_time()
        system = build_system(c)
        s = assemble(system, list(system.parts))
        static_equilibrium(s, s.load, np.zeros(len(s.contacts)), 0.0)
        Newmark(s, **c.integrator_options())._factor(c.solver.dt)
        best = min(best, time.thread_time() - t0)
    return best


def test_setup_time_is_linear_in_the_number_of_sleepers():
    setup_time(200, 1)  # warm the imports and caches
    ratio = setup_time(4000) / setup_time(1000)
    assert ratio < 6.0, f"set-up time x{ratio:.1f} for 4x the sleepers (linear: 4, quadratic: 16)"


def test_record_buffer_is_bounded_in_bytes(monkeypatch):
    rec = Record.allocate(np.arange(100_005), 2, 2000)  # 100 000 sleepers: 1.6 GB asked
    assert 1 <= len(rec.t) < 2000
    assert rec.x.nbytes + rec.tfy.nbytes <= newmark.RECORD_BYTES
    assert len(Record.allocate(np.arange(90), 1, 2000).t) == 2000  # small rows: as asked
    monkeypatch.setattr(newmark, "RECORD_BYTES", 1000)
    assert len(Record.allocate(np.arange(200), 1, 2000).t) == 1  # at least one row


def test_byte_bounded_buffer_equals_fewer_flush_rows(tmp_path, monkeypatch):
    """A buffer cut to k rows by the byte budget gives the rows of ``output.flush_rows = k``
    (each refill restarts the kernel: round-off differs from 2000 rows by ~4e-12)."""
    run = ("solver.t_end=0.002", "output.dt=1e-5", "output.snapshot_times=[0.001]",
           "output.sleepers='all'")
    run_monolithic(case(*run, "output.flush_rows=7"), tmp_path / "rows.nc")
    monkeypatch.setattr(newmark, "RECORD_BYTES", 7 * 8 * 85)  # 7 rows of 85 values
    run_monolithic(case(*run), tmp_path / "bytes.nc")
    with open_result(tmp_path / "rows.nc") as a, open_result(tmp_path / "bytes.nc") as b:
        assert a.sizes["time"] == b.sizes["time"] == 201
        assert b.attrs["status"] == "completed"
        for name in ("time", "contact_force", "sleeper_displacement", "rail_deflection"):
            assert np.array_equal(a[name].values, b[name].values), name


@pytest.mark.slow
def test_documented_maximum_track_runs(tmp_path):
    c = case("track.n_sleepers=100000", "solver.t_end=2e-5", "output.snapshot_times=[2e-5]")
    out = run_monolithic(c, tmp_path / "long.nc")
    with open_result(out) as r:
        assert r.attrs["status"] == "completed"
        n_nodes = 99_999 * c.track.elements_per_bay + 1
        assert (r.sizes["time"], r.sizes["sleeper"], r.sizes["x"]) == (3, 100_000, n_nodes)
        assert np.all(np.isfinite(r["sleeper_displacement"].values))
        assert 0 < float(r["contact_force"][-1, 0]) < 2 * c.static_wheel_load
