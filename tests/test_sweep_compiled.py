"""The compiled whole-run loop (fleetctl.sim.compiled, the campaigns' fast path) agrees with
``fleetctl sim``'s reference integrator on random flocking missions (leaderless and with a
virtual leader, 1-D to 3-D), to round-off; its kernels are checked one by one, and its results do
not depend on the vector width."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fleetctl.mission import mission_from_dict
from fleetctl.sim import simulate
from fleetctl.sim.compiled import simulate_summary, supports

EXACT = ("edges_lost", "edges_added", "n_switches", "connected_throughout", "clamp_engaged_steps",
         "steps", "n_draws")
CLOSE = ("min_pair_distance", "max_input_ratio", "final_velocity_spread", "final_position_spread",
         "energy_initial", "energy_final", "leader_tracking_error_final")


def _mission(rng, dim, leader, n):
    box = [[0.0, 1.2 * n ** (1 / dim)]] * dim
    m = {
        "name": "cmp", "law": "flocking", "dim": dim, "duration": 4.0, "dt": 0.02, "seed": 0,
        "agents": {"count": n, "input_bound": [float(x) for x in rng.uniform(1.0, 3.0, n)],
                   "mass": [float(x) for x in rng.uniform(0.5, 2.0, n)], "sensing_radius": 2.0,
                   "initial": {"position": {"box": box}, "velocity": {"box": [[-0.8, 0.8]] * dim},
                               "resample_until_valid": ["connected"]}},
        "hysteresis": float(rng.choice([0.1, 1.0])),
        "gains": {"velocity_gain": float(rng.uniform(0.5, 2.0))},
    }
    if leader:
        m["leader"] = {"position": [0.5] * dim, "velocity": [0.3] + [0.0] * (dim - 1),
                       "informed": [1, 2], "gain": 0.5}
        if dim >= 2:
            m["leader"]["acceleration"] = {"kind": "turn", "angular_rate": 0.2}
    return mission_from_dict(m)


@pytest.mark.parametrize("case", range(8))
def test_compiled_loop_matches_reference(case):
    rng = np.random.default_rng(100 + case)
    dim = (2, 3, 2, 1, 2, 3, 2, 2)[case]
    leader = case % 2 == 1
    m = _mission(rng, dim, leader, int(rng.integers(4, 12)))
    assert supports(m)
    ref = simulate(m, seed=case).summary
    fast = simulate_summary(m, seed=case)
    for k in EXACT:
        assert fast[k] == ref[k], k
    for k in CLOSE:
        if ref[k] is None:
            assert fast[k] is None, k
        else:
            assert fast[k] == pytest.approx(ref[k], rel=1e-8, abs=1e-10), k
    assert fast["energy_increase_max"] == pytest.approx(ref["energy_increase_max"], abs=1e-9)
    assert fast["theorem_conditions"] == ref["theorem_conditions"]


def test_compiled_loop_handles_edge_changes_and_rebuilds():
    """A spread-out fleet that gains edges (and neighbour-list rebuilds) over a longer run."""
    rng = np.random.default_rng(7)
    m = _mission(rng, 2, False, 16).with_overrides({"duration": 12.0, "hysteresis": 1.0})
    ref = simulate(m, seed=3).summary
    fast = simulate_summary(m, seed=3, skin=0.05)  # a thin skin forces frequent rebuilds
    assert ref["edges_added"] > 0
    for k in EXACT:
        assert fast[k] == ref[k], k
    assert fast["min_pair_distance"] == pytest.approx(ref["min_pair_distance"], rel=1e-8)
    assert fast["final_velocity_spread"] == pytest.approx(ref["final_velocity_spread"], rel=1e-6, abs=1e-9)


def test_unsupported_missions_are_refused(mission_dict):
    m = mission_from_dict(mission_dict)  # consensus-digraph
    assert not supports(m)
    with pytest.raises(ValueError):
        simulate_summary(m)


def test_fast_tanh_matches_numpy_everywhere():
    from numba import njit

    from fleetctl.sim.compiled.law_kernels import tanh

    @njit
    def apply(x, out):
        for i in range(x.shape[0]):
            out[i] = tanh(x[i])

    x = np.concatenate([np.linspace(-40, 40, 400001), np.logspace(-300, 1.5, 2000),
                        -np.logspace(-300, 1.5, 2000), [0.0, 0.625, -0.625, 22.0, -22.0]])
    out = np.empty_like(x)
    apply(x, out)
    ref = np.tanh(x)
    assert np.all(np.abs(out - ref) <= 6e-16 * np.maximum(np.abs(ref), 1e-300) + 1e-300)
    assert np.array_equal(np.sign(out), np.sign(ref))


def test_short_tanh_matches_numpy_below_its_bound():
    from numba import njit

    from fleetctl.sim.compiled.law_kernels import tanh_nd_small

    @njit
    def apply(x, out):
        for i in range(x.shape[0]):
            a, b = tanh_nd_small(x[i])
            out[i] = a / b

    x = np.concatenate([np.linspace(-0.6249, 0.6249, 200001), np.logspace(-300, -0.21, 2000),
                        -np.logspace(-300, -0.21, 2000), [0.0]])
    out = np.empty_like(x)
    apply(x, out)
    ref = np.tanh(x)
    assert np.all(np.abs(out - ref) <= 6e-16 * np.abs(ref) + 1e-300)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_neighbour_candidates_are_exactly_the_close_pairs(dim):
    """The cell-grid candidate list equals a k-d tree's pairs, sorted by (a, b), on dense grids,
    sparse (spread-out) fleets, coincident agents and tiny fleets."""
    from scipy.spatial import cKDTree

    from fleetctl.sim.compiled.cells import candidates

    rng = np.random.default_rng(dim)
    for N, box in ((1000, 30.0), (300, 1e6), (60, 3.0), (5, 0.0), (2, 1.0), (1, 5.0)):
        P = rng.uniform(0, box, (N, dim)) if box > 0 else np.zeros((N, dim))
        Y = np.hstack([P, rng.normal(size=(N, dim))])
        a, b = candidates(Y, 2.2, (0,) * dim)
        got = list(zip(a.tolist(), b.tolist()))
        assert got == sorted(got)
        d = np.linalg.norm(P[:, None] - P[None], axis=-1)
        ref = {(i, j) for i in range(N) for j in range(i + 1, N) if d[i, j] < 2.2}
        assert set(got) == ref and len(got) == len(ref)
        if N > 1:
            assert ref == set(cKDTree(P).query_pairs(2.2 - 1e-12))


_BITS = r"""
import json, re
import fleetctl  # first, as the CLI does: fleetctl.simd sets numba's vector width before numba loads
import numpy as np
from numba import njit, types
from fleetctl.mission import mission_from_dict
from fleetctl.sim.compiled import forces, simulate_summary
from fleetctl.sim.compiled.jit import FM

out = {}
for dim in (2, 3):
    m = mission_from_dict({"name": "bits", "law": "flocking", "dim": dim, "duration": 3.0, "dt": 0.02,
        "seed": 3, "agents": {"count": 40, "input_bound": 1.5, "sensing_radius": 2.0,
        "initial": {"position": {"box": [[0.0, 40 ** (1 / dim) * 1.1]] * dim},
                    "velocity": {"box": [[-1.0, 1.0]] * dim}}}, "hysteresis": 0.2})
    s = simulate_summary(m, seed=5)
    out[dim] = {k: (v.tobytes().hex() if isinstance(v, np.ndarray) else float(v).hex() if isinstance(v, float) else v)
                for k, v in s.items() if k not in ("wall_s", "theorem_conditions")}
# the vector width LLVM uses in this process: the packed division of the 2-D per-pair loop,
# compiled afresh (the cache keeps object code, not assembly)
f = njit(**{k: v for k, v in FM.items() if k != "cache"})(forces._pair_loop.py_func)
A2, A1, f64 = types.Array(types.float64, 2, "C"), types.Array(types.float64, 1, "C"), types.float64
sig = (A2, types.int64, f64, f64, f64, f64, f64, A1, A2, types.boolean, types.UniTuple(types.int64, 2))
f.compile(sig)
regs = re.findall(r"\bv?divpd\b[^\n]*?%([xyz])mm", f.inspect_asm(sig))
print(json.dumps({"width": max([{"x": 128, "y": 256, "z": 512}[r] for r in regs], default=0), "bits": out}))
"""


def _vector_width_variants():
    """{label: (environment changes, the widest vector width [bit] LLVM must then use)} for the
    widths this host offers: numba's default (256 with AVX; fleetctl.simd makes it 512 on
    AVX-512 hosts), the opt-out FLEETCTL_VECTOR_WIDTH=256, and 128 (LLVM's prefer-128-bit
    tuning: AVX and FMA kept, 128-bit vectors). One variant per distinct width."""
    import llvmlite.binding as llb

    from fleetctl import simd

    features = llb.get_host_cpu_features().flatten()
    has = set(features.split(","))
    # 512 where fleetctl.simd asks for it (its own test of the host, which also reads /proc/cpuinfo)
    widest = 512 if "+avx512f" in has and simd._host_has_avx512() else 256 if "+avx" in has else 128
    variants = {"default": ({}, widest),
                "FLEETCTL_VECTOR_WIDTH=256": ({"FLEETCTL_VECTOR_WIDTH": "256"}, min(widest, 256)),
                "prefer-128-bit": ({"NUMBA_CPU_FEATURES": features + ",+prefer-128-bit"}, 128)}
    out, seen = {}, set()
    for label, (env, width) in variants.items():
        if width not in seen:
            seen.add(width)
            out[label] = (env, width)
    return out


@pytest.mark.slow
@pytest.mark.timeout(1200)  # each new vector width compiles the loop afresh (a minute or two)
def test_results_are_bit_identical_at_every_vector_width():
    """The kernels never reassociate, so a run gives the same bits at every vector width the host
    offers (fleetctl.simd asks for 512-bit vectors on AVX-512 hosts; FLEETCTL_VECTOR_WIDTH=256
    opts out). Each width runs in its own process (numba reads its CPU settings once, at
    import), which also reports the width LLVM used for the per-pair loop, so the comparison is
    between genuinely different widths."""
    import os
    import platform
    import subprocess
    import sys

    if platform.machine().lower() not in ("x86_64", "amd64"):
        pytest.skip(f"vector widths are selected by x86 CPU features; this host is {platform.machine()}")
    variants = _vector_width_variants()
    if len(variants) < 2:
        pytest.skip("this host offers one vector width (128-bit, no AVX): nothing to compare")
    procs, results = {}, {}
    try:
        for label, (extra, _) in variants.items():  # concurrently: compiling is most of the time
            env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CPU_FEATURES", "FLEETCTL_VECTOR_WIDTH")}
            env.update(extra)
            # at nice 10: compiling saturates the machine's cores for a minute, and real-time
            # flights of the other worker (mock, PX4) must keep their 20 Hz beside it
            procs[label] = subprocess.Popen([sys.executable, "-c", _BITS], env=env, stdout=subprocess.PIPE,
                                            stderr=subprocess.PIPE, text=True, preexec_fn=lambda: os.nice(10))
        for label, proc in procs.items():
            stdout, stderr = proc.communicate(timeout=1100)
            assert proc.returncode == 0, f"{label}: {stderr[-2000:]}"
            results[label] = json.loads(stdout.strip().splitlines()[-1])
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    for label, (_, width) in variants.items():
        assert results[label]["width"] == width, (label, results[label]["width"], width)
    first, *others = variants
    for label in others:
        assert results[label]["bits"] == results[first]["bits"], (first, label)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_vector_gather_and_scatter_equal_the_scalar_loops(dim):
    """The gather/scatter intrinsics (agent rows as vectors, 4 × 2n transpose) give exactly the
    scalar loops' values, including pairs that share agents within a group of four."""
    from numba import njit

    from fleetctl.sim.compiled.vector import gather4, scatter4

    @njit
    def vec(Y, ea, eb, ne, D, G, U, dims):
        k = 0
        while k + 4 <= ne:
            gather4(Y, ea, eb, k, D, dims)
            scatter4(G, ea, eb, k, U, dims)
            k += 4
        return k

    @njit
    def scalar(Y, ea, eb, ne, D, G, U, dims):
        n = len(dims)
        for k in range(ne):
            a, b = ea[k], eb[k]
            for c in range(2 * n):
                D[c, k] = Y[a, c] - Y[b, c]
            for c in range(n):
                U[a, c] -= G[c, k]
                U[b, c] += G[c, k]

    rng = np.random.default_rng(11 + dim)
    N, ne = 50, 4 * 300
    Y = rng.normal(size=(N, 2 * dim)) * 10 ** rng.uniform(-3, 3, (N, 2 * dim))
    ea = np.sort(rng.integers(0, N - 1, ne))
    eb = np.minimum(ea + rng.integers(1, 5, ne), N - 1)
    G = rng.normal(size=(dim + 1, ne))
    D1, D2 = np.zeros((2 * dim, ne)), np.zeros((2 * dim, ne))
    U1 = rng.normal(size=(N, dim))
    U2 = U1.copy()
    assert vec(Y, ea, eb, ne, D1, G, U1, (0,) * dim) == ne
    scalar(Y, ea, eb, ne, D2, G, U2, (0,) * dim)
    assert np.array_equal(D1, D2) and np.array_equal(U1, U2)


def test_every_kernel_is_cached_under_one_stamp_for_the_package(tmp_path):
    """numba stamps a cache entry with the source of its own file only, and the kernels inline
    functions of sibling modules: every kernel of the package is cached through the package's
    locator, whose stamp holds a digest of all its modules, so editing any module recompiles all."""
    import shutil
    from pathlib import Path

    from numba.core.registry import CPUDispatcher

    from fleetctl.sim.compiled import cells, energy, forces, hysteresis, jit, law_kernels, loop, vector

    mods = (cells, energy, forces, hysteresis, law_kernels, loop, vector)
    kernels = [obj for mod in mods for obj in vars(mod).values()
               if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == mod.__name__]
    assert len(kernels) >= 25
    assert jit.REGISTERED
    for k in kernels:
        loc = k._cache._impl.locator
        assert isinstance(loc, jit._PackageLocator), k
        assert loc.get_source_stamp()[1] == jit.SOURCE_DIGEST
        assert Path(loc.get_cache_path()).is_dir()
    for f in Path(jit.__file__).parent.glob("*.py"):
        shutil.copy(f, tmp_path / f.name)
    assert jit.source_digest(tmp_path) == jit.SOURCE_DIGEST
    for f in sorted(tmp_path.glob("*.py")):  # any module's edit changes the stamp
        text = f.read_bytes()
        f.write_bytes(text + b"\n")
        assert jit.source_digest(tmp_path) != jit.SOURCE_DIGEST, f.name
        f.write_bytes(text)
