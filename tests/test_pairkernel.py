"""The minimiser's numba pair kernel (``_pairkernel``) computes what the JAX kernel does."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jamjax
from jamjax import _energy, _pairkernel
from jamjax._jam import _problem, _setup

pytestmark = pytest.mark.skipif(not _pairkernel.available(),
                                reason="numba is not installed or the backend is not CPU")


def _configuration(dim, n=96, seed=0):
    """A dense random bidisperse configuration (many overlaps, φ ≈ 0.9) and its pair list with
    the awkward slots: padding (index n), a self pair, a pair across the periodic boundary and
    two droplets at the same point."""
    rng = np.random.default_rng(seed)
    radii = np.where(rng.random(n) < 0.5, 1.05, 0.95)
    vol = np.sum(4 / 3 * np.pi * radii**3) if dim == 3 else np.sum(np.pi * radii**2)
    box = (vol / 0.9) ** (1 / dim) * np.linspace(0.9, 1.1, dim)
    s = rng.random((n, dim))
    s[1] = s[0]                                   # coincident centres
    s[2], s[3] = 0.001, 0.999                     # a contact through the boundary
    i, j = np.triu_indices(n, 1)
    pairs = np.concatenate([np.stack([i, j]), [[5, n, n], [5, 7, n]]], axis=1)  # self pair, padding
    return jnp.asarray(s), jnp.asarray(box), jnp.asarray(radii), jnp.asarray(pairs, jnp.int32)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("alpha", [1.0, 1.5])
@pytest.mark.parametrize("equal", [False, True])
def test_numba_kernel_equals_the_jax_kernel(dim, alpha, equal):
    """Forces, virial, energy, force sum and contact count agree to rounding (1e-12 relative):
    bidisperse and equal radii, Princen α = 1 (fast path) and α = 1.5, 2D and 3D."""
    s, box, radii, pairs = _configuration(dim)
    if equal:
        radii = jnp.float64(1.0)
    ref = _energy.forces_and_virial(s, box, radii, alpha, pairs)
    got = jax.jit(_pairkernel.forces_and_virial)(s, box, radii, alpha, pairs)
    assert float(ref.n_contacts) > 100                       # a dense state: the test bites
    for name, a, b in zip(ref._fields, got, ref):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(ref.force))),
                                   err_msg=name)
    # the coincident pair is pushed apart along +x (the JAX kernel's subgradient)
    only = jnp.asarray([[0], [1]], jnp.int32)
    f01 = _pairkernel.forces_and_virial(s, box, radii, alpha, only).force
    assert float(f01[0, 0]) > 0 and float(f01[1, 0]) == -float(f01[0, 0])


def test_numba_kernel_batched_and_differentiated():
    """Under vmap (one call per replica) and jvp (the JAX kernel's tangent) it agrees too."""
    s, box, radii, pairs = _configuration(3, n=48)
    ss = jnp.stack([s, jnp.mod(s + 0.01, 1.0)])
    vir = lambda k: lambda s: k(s, box, radii, 1.0, pairs).virial     # noqa: E731
    np.testing.assert_allclose(jax.vmap(vir(_pairkernel.forces_and_virial))(ss),
                               jax.vmap(vir(_energy.forces_and_virial))(ss), rtol=1e-12)
    np.testing.assert_allclose(jax.jacfwd(vir(_pairkernel.forces_and_virial))(s),
                               jax.jacfwd(vir(_energy.forces_and_virial))(s), rtol=1e-10, atol=1e-10)


def test_kernel_choice(monkeypatch):
    assert _pairkernel.resolve("auto", jnp.float64) == "numba"
    assert _pairkernel.resolve("auto", jnp.float32) == "jax"        # float64 only
    assert _pairkernel.resolve("jax", jnp.float64) == "jax"
    with pytest.raises(ValueError, match="float32"):
        _pairkernel.resolve("numba", jnp.float32)
    with pytest.raises(ValueError, match="'auto', 'jax' or 'numba'"):
        _pairkernel.resolve("fortran", jnp.float64)
    monkeypatch.setenv("JAMJAX_PAIR_KERNEL", "jax")
    assert _pairkernel.resolve("auto", jnp.float64) == "jax"
    assert _pairkernel.resolve("numba", jnp.float64) == "numba"     # the problem's own choice wins


def test_minimiser_trajectory_is_the_same_with_either_kernel():
    """600 FIRE steps compressing a bidisperse N = 128 packing at fixed pressure, lists rebuilt
    as asked: positions and box agree to 1e-9 between the kernels (sums round differently;
    FIRE is not chaotic over this stretch), and the list counts are identical."""
    from test_slots import _relax

    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": 128, "state.pressure_Pa": 100.0,
                                                       "run.pairs": "cell_list"})
    st = _setup(scene, 0)
    base = _problem(scene, st)
    out = {k: _relax(dataclasses.replace(base, pair_kernel=k), st, 600, 1) for k in ("jax", "numba")}
    (s0, b0, pl0, c0), (s1, b1, pl1, c1) = out["jax"], out["numba"]
    d = np.mod(s1 - s0 + 0.5, 1.0) - 0.5
    np.testing.assert_allclose(d * b0[:, None, :], 0.0, atol=1e-9)
    np.testing.assert_allclose(b1, b0, rtol=1e-10)
    assert c0 == c1
    assert float(np.max(np.abs(b1 - st.box0))) > 1e-3                 # it did move


@pytest.mark.parametrize("dim, n, side", [(3, 700, 17.0), (2, 900, 60.0), (3, 300, 8.5)])
def test_cell_list_pairs_equal_the_kd_tree_pairs(dim, n, side):
    """The host outer list's numba cell list gives exactly the periodic k-d tree's pairs, in
    the same (i, j) order — random positions in an orthorhombic box (3 cells on the shortest
    side in the last case), including the retry when the first output array is too small."""
    from scipy.spatial import cKDTree

    from jamjax._celllist import cell_pairs

    rng = np.random.default_rng(dim * n)
    box = side * np.linspace(1.0, 1.3, dim)
    x = rng.random((n, dim)) * box
    cutoff = 2.8
    ncell = np.floor(box / cutoff).astype(np.int64)
    assert ncell.min() >= 3
    ref = cKDTree(x, boxsize=box).query_pairs(cutoff, output_type="ndarray")
    ref = ref[np.lexsort((ref[:, 1], ref[:, 0]))]
    assert len(ref) > n                                   # dense enough to mean something
    got, count = cell_pairs(x, box, cutoff, ncell, 10)
    assert count == len(ref) and got.shape[0] == 10       # too small: the count says so
    got, count = cell_pairs(x, box, cutoff, ncell, count)
    np.testing.assert_array_equal(got[:count], ref)


def _minimise(scene, fuse, B=1):
    """The scene's protocol for ``B`` replicas (seeds 0 …), FIRE's inner loop fused or not."""
    from jamjax._jam import batch_radii, run_protocol, schedule_of

    setups = [_setup(scene, seed) for seed in range(B)]
    problem = dataclasses.replace(_problem(scene, *setups), fuse_loop=fuse)
    p_hat = setups[0].units.reduced_pressure(scene.state.pressure_Pa) if scene.fixed_pressure else None
    return run_protocol(scene, problem, setups, [schedule_of(scene, p_hat)] * B,
                        np.stack([st.s0 for st in setups]), np.stack([st.box0 for st in setups]),
                        batch_radii(setups), label="test", progress=False)


@pytest.mark.parametrize("B, box", [(1, "isotropic"), (2, "isotropic"), (1, "orthorhombic")])
def test_fused_fire_loop_follows_the_xla_trajectory(B, box):
    """600 FIRE steps compressing a bidisperse N = 128 packing at fixed pressure from its random
    start (lists re-pruned and rebuilt as the runner asks), the inner loop fused into one custom
    call or run as XLA ops: positions and box agree to 1e-9 and the list counts are identical,
    for one replica, a ``map`` batch of two and an orthorhombic box."""
    from test_slots import _relax

    scene = jamjax.Scene.preset("bidisperse").updated(
        {"particles.n": 128, "state.pressure_Pa": 100.0, "run.pairs": "cell_list", "state.box": box})
    st = _setup(scene, 0)
    base = _problem(scene, st)
    assert base.fused(jnp.float64, "map")
    out = {f: _relax(dataclasses.replace(base, fuse_loop=f), st, 600, B) for f in (False, True)}
    (s0, b0, _, c0), (s1, b1, _, c1) = out[False], out[True]
    d = np.mod(s1 - s0 + 0.5, 1.0) - 0.5
    np.testing.assert_allclose(d * b0[:, None, :], 0.0, atol=1e-9)
    np.testing.assert_allclose(b1, b0, rtol=1e-10)
    assert c0 == c1
    assert float(np.max(np.abs(b1 - st.box0))) > 1e-3                 # it did move
    if box == "orthorhombic":
        assert float(np.ptp(b1[0])) > 1e-6                            # and not isotropically


FUSED_CASES = {
    "3d fixed pressure": ({"particles.n": 128, "run.pairs": "cell_list"}, 1),
    "3d fixed pressure, map batch of 2": ({"particles.n": 128, "run.pairs": "cell_list"}, 2),
    "2d fixed volume, dense": ({"particles.n": 64, "run.dimension": 2, "run.pairs": "dense"}, 1),
}


@pytest.mark.parametrize("case", list(FUSED_CASES))
def test_fused_fire_loop_converges_like_the_xla_loop(case):
    """Jamming small packings to convergence with the default protocol (a pressure continuation
    of two stages to tolerance 1e-8; a fixed-volume stage in 2D) with the fused and the XLA inner
    loop: the same status, the first stage in the same number of steps (±1 % in a batch), the
    whole run within 3 %
    (the last digits differ, and a tight final stage amplifies that), and the same jammed state
    (box to 1e-9, energy to 1e-7)."""
    overrides, B = FUSED_CASES[case]
    scene = jamjax.Scene.preset("bidisperse").updated(overrides)
    if overrides.get("run.dimension") == 2:             # fixed volume: no pressure target
        d = scene.to_dict()
        d["state"].pop("pressure_Pa")
        d["state"]["volume_fraction"] = 0.88
        scene = jamjax.Scene.from_dict(d)
    ref, got = _minimise(scene, False, B), _minimise(scene, True, B)
    np.testing.assert_array_equal(got.status, ref.status)
    assert np.all(ref.status == 1) and np.all(ref.steps > 300)        # converged, after work
    first = [[h[0]["steps"] for h in r.history] for r in (got, ref)]
    if B == 1:
        assert first[0] == first[1]
    else:   # the batch's lists are re-pruned on another schedule: same pairs, other slots
        np.testing.assert_allclose(*first, rtol=0.01)
    np.testing.assert_allclose(got.steps, ref.steps, rtol=0.03)
    np.testing.assert_allclose(got.box, ref.box, rtol=1e-9)
    np.testing.assert_allclose(got.energy, ref.energy, rtol=1e-7)


def test_fused_fire_loop_is_used_where_it_applies(monkeypatch):
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": 64})
    prob = _problem(scene, _setup(scene, 0))
    assert prob.fused(jnp.float64, "map")
    assert not prob.fused(jnp.float64, "vmap")                    # forced vmap: the XLA loop
    assert not prob.fused(jnp.float32, "map")                     # float32: JAX kernel, XLA loop
    assert not dataclasses.replace(prob, integrator="damped_md").fused(jnp.float64, "map")
    assert not dataclasses.replace(prob, pair_kernel="jax").fused(jnp.float64, "map")
    monkeypatch.setenv("JAMJAX_FUSE_LOOP", "0")
    assert not prob.fused(jnp.float64, "map")


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("equal", [False, True])
def test_numba_prune_selects_what_the_jax_prune_selects(dim, equal, monkeypatch):
    """``PairSearch.prune`` by the numba custom call and by JAX ops: the same inner list (pairs,
    order, padding) and count, from an outer list with padding, a self pair and a pair across
    the boundary; and the overflow count when the capacity is too small."""
    from jamjax._neighbors import PairList, PairSearch, HostPairs

    s, box, radii, pairs = _configuration(dim)
    if equal:
        radii = jnp.float64(1.0)
    n = s.shape[0]
    search = PairSearch("cell_list", n, dim, 2.1, skin=0.3)
    z = jnp.zeros((), jnp.int32)
    for capacity in (pairs.shape[1], 50):
        pl = PairList(jnp.zeros((2, capacity), jnp.int32), s, box, s, box, z,
                      jnp.zeros(2, jnp.int32), z, HostPairs(pairs))
        got = search.prune(s, box, radii, pl)
        monkeypatch.setenv("JAMJAX_PAIR_KERNEL", "jax")
        ref = search.prune(s, box, radii, pl)
        monkeypatch.delenv("JAMJAX_PAIR_KERNEL")
        assert int(ref.count) > 100
        assert int(got.count) == int(ref.count)
        assert int(got.error) == int(ref.error) == (0 if capacity > int(ref.count) else 2)
        np.testing.assert_array_equal(got.idx, ref.idx)


def test_cached_handlers_load_without_numba_s_full_start_up():
    """jamjax's numba functions load from numba's cache without refreshing numba's target
    context (``_numbacache``: ~0.4 s of every process): in a fresh process with the cache warm,
    building the handlers and running the cell list imports none of numba's NumPy lowering
    (numba.np.linalg, which imports scipy.linalg) — and the handlers still run."""
    import subprocess
    import sys

    from jamjax import _celllist, _pairkernel_numba
    for h in (_pairkernel_numba.make_handler(3, False), _pairkernel_numba.make_fire_handler(3, False, 1),
              _pairkernel_numba.make_prune_handler(3, False)):
        assert h._cache.load_overload.__qualname__.startswith("_skip_refresh")   # warms the cache too
    assert _celllist.cell_pairs._cache.load_overload.__qualname__.startswith("_skip_refresh")
    x = np.random.default_rng(1).random((300, 3)) * 8.5
    _celllist.cell_pairs(x, np.full(3, 8.5), 1.0, np.full(3, 4), 10)       # compiles if it must
    code = (
        "import sys, numpy as np\n"
        "from jamjax import _pairkernel_numba as k, _celllist\n"
        "k.make_handler(3, False); k.make_fire_handler(3, False, 1); k.make_prune_handler(3, False)\n"
        "x = np.random.default_rng(1).random((300, 3)) * 8.5\n"
        "p, n = _celllist.cell_pairs(x, np.full(3, 8.5), 1.0, np.full(3, 4), 10)\n"
        "print(n > 0, 'numba.np.linalg' in sys.modules, 'scipy.linalg' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "False", "False"], out.stdout + out.stderr
