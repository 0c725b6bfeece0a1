"""The conformance suite: the jax and numba backends compute the same physics.

Forces, energies and virials on stored configurations (tests/data/configurations.npz: 2D and 3D,
equal and unequal radii, α = 1 and 1.5, walls) against the JAX reference (``jamjax.physics``) and
the NumPy analysis of a Packing; the same inner lists; the same 600-step FIRE trajectory from a
random start; the same converged statistics over seeds; which backend ``auto`` picks."""

import warnings
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import jamjax
import jamjax.observables as obs
from jamjax.backends import kernels, list_kernels, resolve_backend
from jamjax.backends import numba as numba_backend
from jamjax.backends.jax import JaxEngine
from jamjax.backends.numba import NumbaEngine, forces_and_virial as numba_forces
from jamjax.contacts import packing_from_positions
from jamjax.minimize import Params
from jamjax.neighbors import device
from jamjax.neighbors.cell_kernel import cell_pairs, cell_pairs_threaded
from jamjax.neighbors.cells import periodic_pairs
from jamjax.neighbors.lists import ListSpec
from jamjax.physics import ColumnTerms, column_forces, forces_and_virial
from jamjax.protocols.schedule import dt_max
from jamjax.protocols.setup import problem_of, setup

DATA = np.load(Path(__file__).parent / "data" / "configurations.npz")


def _stored(dim, equal):
    s, box, radii, pairs = (DATA[f"{k}{dim}"] for k in ("s", "box", "radii", "pairs"))
    return s, box, (np.array(1.0) if equal else radii), pairs


def _assert_same(got, ref, scale):
    for name, a, b in zip(ref._fields, got, ref):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12 * scale,
                                   err_msg=name)


# --------------------------------------------------------------------------- the kernels


def _law_keywords(law, alpha):
    return {"alpha": alpha} if law == "princen" else {"law": law, "exponent": alpha + 1.0}


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("alpha", [1.0, 1.5])
@pytest.mark.parametrize("equal", [False, True])
@pytest.mark.parametrize("law", ["princen", "soft_sphere"])
def test_forces_energies_virials_agree_to_1e_12(dim, alpha, equal, law, x64):
    """numba kernels = the JAX reference on a dense configuration (with padding, a self pair,
    a pair through the boundary and coincident centres): forces, virial, energy, force sum and
    contact count to 1e-12; and the NumPy analysis of the same state (``packing_from_positions``:
    net forces, stress) agrees too. Both laws: Princen α = 1, 1.5 and the soft sphere a = 2
    (harmonic), 2.5 (Hertz)."""
    s, box, radii, pairs = _stored(dim, equal)
    ref = forces_and_virial(jnp.asarray(s), jnp.asarray(box), jnp.asarray(radii), alpha,
                            jnp.asarray(pairs), law_name=law)
    got = numba_forces(s, box, radii, alpha, pairs, law_name=law)
    assert float(ref.n_contacts) > 100                       # a dense state: the test bites
    scale = float(jnp.max(jnp.abs(ref.force)))
    _assert_same(got, ref, scale)
    # the coincident pair is pushed apart along +x
    only = np.array([[0], [1]], np.int32)
    f01 = numba_forces(s, box, radii, alpha, only, law_name=law).force
    assert f01[0, 0] > 0 and f01[1, 0] == -f01[0, 0]
    # the analysis: the same forces and the virial pressure from the contacts alone (without
    # the coincident pair, which has no direction)
    s2 = s.copy()
    s2[1] = np.mod(s2[1] + 0.5, 1.0)
    p = packing_from_positions(s2 * box, np.broadcast_to(radii, (s.shape[0],)), box,
                               **_law_keywords(law, alpha))
    ref2 = forces_and_virial(jnp.asarray(s2), jnp.asarray(box), jnp.asarray(radii), alpha,
                             jnp.asarray(pairs), law_name=law)
    np.testing.assert_allclose(obs.net_forces(p), ref2.force, rtol=1e-11, atol=1e-11 * scale)
    np.testing.assert_allclose(np.diag(obs.stress_tensor(p)) * np.prod(box), ref2.virial,
                               rtol=1e-11)
    assert p.energy == pytest.approx(float(ref2.energy), rel=1e-12)


@pytest.mark.parametrize("alpha", [1.0, 1.5])
def test_walls_and_body_force_agree_to_1e_12(alpha, x64):
    """A column between walls (a droplet pressed on the bottom, one just touching it, one on
    the top): the numba kernels' walls and weights = ``physics.column_forces`` + pairs."""
    s, box, radii, pairs = (DATA[k] for k in ("s_col", "box_col", "radii_col", "pairs_col"))
    terms = ColumnTerms(*map(float, DATA["column"]))
    res = forces_and_virial(jnp.asarray(s), jnp.asarray(box), jnp.asarray(radii), alpha,
                            jnp.asarray(pairs))
    f_ext, u_ext, f_wall, n_wall = column_forces(jnp.asarray(s), jnp.asarray(box),
                                                 jnp.asarray(radii), alpha, terms)
    ref = res._replace(force=res.force + f_ext, energy=res.energy + u_ext,
                       force_sum=res.force_sum + f_wall, n_contacts=res.n_contacts + n_wall)
    assert int(n_wall) >= 3 and float(jnp.min(f_ext[:, 2])) < 0   # both walls touched
    got = numba_forces(s, box, radii, alpha, pairs, column=terms)
    _assert_same(got, ref, float(jnp.max(jnp.abs(ref.force))))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("equal", [False, True])
def test_prune_selects_the_same_inner_list(dim, equal, x64):
    """The numba prune and the JAX prune (``neighbors.device``) keep the same pairs, in the same
    order, from an outer list with padding, a self pair and a pair across the boundary; both
    flag an overflow when the capacity is too small. The numba prune's periodic images make
    the listed forces those of the minimum image to the bit, also after the droplets moved."""
    s, box, radii, pairs = _stored(dim, equal)
    n = s.shape[0]
    spec = ListSpec("cell_list", n, dim, 2.1, skin=0.3)
    for capacity in (pairs.shape[1], 50):
        idx = np.zeros((2, capacity), np.int32)
        shift = np.full((dim, capacity), np.nan)
        count = list_kernels.prune(s, box, np.asarray(radii, np.float64), pairs, spec.skin, idx,
                                   shift)
        kept = min(count, capacity)
        ds = s[idx[0, :kept]] - s[idx[1, :kept]]
        np.testing.assert_array_equal(shift[:, :kept], -np.rint(ds).T)
        np.testing.assert_array_equal(shift[:, kept:], 0.0)
        assert np.any(shift != 0.0)                   # a pair across the boundary is listed
        if capacity >= count:
            _assert_listed_forces_exact(s, box, radii, idx, shift)

        class Outer:      # the only field of a jax-md list that the prune reads
            idx = jnp.asarray(pairs)

        z = jnp.zeros((), jnp.int32)
        pl = device.DeviceLists(jnp.zeros((2, capacity), jnp.int32), jnp.asarray(s),
                                jnp.asarray(box), jnp.asarray(s), jnp.asarray(box), z, z, Outer())
        ref = device.prune(spec, jnp.asarray(s), jnp.asarray(box), jnp.asarray(radii), pl)
        assert int(ref.count) > 100 and count == int(ref.count)
        assert int(ref.error) == (0 if capacity >= count else 2)
        np.testing.assert_array_equal(idx, np.asarray(ref.inner))


def _assert_listed_forces_exact(s, box, radii, idx, shift):
    """``pair_forces`` through the stored images = through the minimum image, to the bit, at
    the pruned positions and after a random move of up to 0.05 (well inside the skin) and a
    box 1 % smaller."""
    rng = np.random.default_rng(7)
    radii = np.asarray(radii, np.float64)
    dims = (0,) * s.shape[1]
    for s1, box1 in ((s, box), (s + rng.uniform(-0.05, 0.05, s.shape) / box, 0.99 * box)):
        got = [np.zeros_like(s), np.zeros(s.shape[1] + 3)]
        ref = [np.zeros_like(s), np.zeros(s.shape[1] + 3)]
        kernels.pair_forces(s1, box1, radii, 1.0, True, False, idx, shift, *got, dims)
        kernels.pair_forces(s1, box1, radii, 1.0, True, False, idx, np.zeros(0), *ref, dims)
        assert ref[1][-1] > 100                             # contacts: the test bites
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("equal", [False, True])
def test_block_sums_are_each_blocks_running_sum_added_in_turn(dim, equal):
    """``pair_forces`` with ``block`` (the order from THREADS_MIN_N droplets, on any number of
    threads), on a pruned list (sorted by i, padding at the end): the forces and contacts of
    one running sum, and the sums (virial, U, Σ f) those of one running sum over each block's
    pairs alone, the blocks' totals added in turn — to the bit, for blocks of 1, 3 and 16
    droplets and one block of all (α = 1: U = Σ f δ / 2 adds up exactly block by block). The
    threaded passes are held to these kernels' order (``test_threads_give_the_same_packing_to_
    the_bit``); this ties that order to one running sum's. A shuffled list: every slot once,
    the same forces as one running sum over it, the sums to 1e-12."""
    s, box, radii, pairs = _stored(dim, equal)
    radii = np.asarray(radii, np.float64)
    n = s.shape[0]
    idx = np.zeros((2, pairs.shape[1]), np.int32)
    shift = np.zeros((dim, pairs.shape[1]))
    count = list_kernels.prune(s, box, radii, pairs, 0.3, idx, shift)
    assert 100 < count < idx.shape[1]                       # padding (index N) at the end
    dims = (0,) * dim

    def run(pairs_, shift_, block=None):
        out = [np.zeros_like(s), np.zeros(dim + 3)]
        kernels.pair_forces(s, box, radii, 1.0, True, False, pairs_, shift_, *out, dims, block)
        return out

    whole = run(idx, shift)
    assert whole[1][-1] > 100                               # contacts: the test bites
    for block in (1, 3, 16, 10 * n):
        force, stats = run(idx, shift, block)
        np.testing.assert_array_equal(force, whole[0])
        ref = np.zeros(dim + 3)
        for lo in range(0, n, block):
            keep = (idx[0] >= lo) & (idx[0] < lo + block)
            if np.any(keep):
                part = run(np.ascontiguousarray(idx[:, keep]),
                           np.ascontiguousarray(shift[:, keep]))[1]
                ref = [a + b for a, b in zip(ref, part)]     # in turn, as the kernel adds
        np.testing.assert_array_equal(stats, ref)
        if block == 3:
            assert not np.array_equal(stats[:dim + 2], whole[1][:dim + 2])   # another order
    order = np.random.default_rng(3).permutation(idx.shape[1])
    mixed, mixed_shift = np.ascontiguousarray(idx[:, order]), np.ascontiguousarray(shift[:, order])
    plain, blocked = run(mixed, mixed_shift), run(mixed, mixed_shift, 16)
    np.testing.assert_array_equal(blocked[0], plain[0])
    assert blocked[1][-1] == plain[1][-1]
    np.testing.assert_allclose(blocked[1], plain[1], rtol=1e-12)


@pytest.mark.parametrize("dim, n, side", [(3, 700, 17.0), (2, 900, 60.0), (3, 300, 8.5)])
def test_cell_list_pairs_equal_the_kd_tree_pairs(dim, n, side):
    """The host cell list gives exactly the periodic k-d tree's pairs, in the same (i, j) order
    — random positions in an orthorhombic box (3 cells on the shortest side in the last case),
    including the retry when the first output array is too small."""
    from scipy.spatial import cKDTree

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
    np.testing.assert_array_equal(periodic_pairs(x, box, cutoff), ref)



@pytest.mark.parametrize("dim, n, side", [(3, 700, 17.0), (2, 900, 60.0)])
def test_threaded_cell_list_gives_the_same_pairs(dim, n, side):
    """The cell list in chunks on numba's threads (the numba engine's outer list on
    run.threads > 1) gives the serial cell list's pairs in the same order, for 1, 2, 3 and 7
    chunks, including the retry when a chunk's rows are too few."""
    rng = np.random.default_rng(dim * n + 1)
    box = side * np.linspace(1.0, 1.3, dim)
    x = rng.random((n, dim)) * box
    cutoff = 2.8
    ncell = np.floor(box / cutoff).astype(np.int64)
    ref, count = cell_pairs(x, box, cutoff, ncell, 40 * n)
    ref = ref[:count]
    assert count > n
    for chunks in (1, 2, 3, 7):
        caps = np.full(chunks, 5, np.int64)
        got, counts = cell_pairs_threaded(x, box, cutoff, ncell, caps)
        assert got.shape[0] == 0 and counts.sum() == count and np.all(counts > 5)
        got, counts = cell_pairs_threaded(x, box, cutoff, ncell, counts)
        np.testing.assert_array_equal(got, ref)
        np.testing.assert_array_equal(periodic_pairs(x, box, cutoff, chunks=chunks), ref)


# --------------------------------------------------------------------------- the engines


def _start(scene, seeds):
    sts = [setup(scene, seed) for seed in seeds]
    problem = problem_of(scene, *sts)
    B = len(sts)
    alpha = scene.material.force_exponent
    params = Params(np.full(B, 1e-2), np.full(B, alpha), np.full(B, 1e-30),
                    np.full(B, dt_max(alpha, 1e-2, scene.material.law)), np.full(B, 10**8),
                    sts[0].radii, np.zeros(B), np.ones(B))
    return problem, np.stack([st.s0 for st in sts]), np.stack([st.box0 for st in sts]), params


TRAJECTORIES = {     # overrides, seeds, tolerance on positions (reduced lengths)
    "isotropic": ({}, [0], 1e-9),
    "orthorhombic": ({"state.box": "orthorhombic"}, [0], 1e-9),
    "batch of 2": ({}, [0, 1], 1e-9),
    # α ≠ 1: XLA's pow and libm's round differently, and FIRE amplifies it (measured: 2e-9)
    "alpha 1.5": ({"material.alpha": 1.5}, [1], 1e-8),
    # the soft sphere's FIRE steps at dt_max = 1 (its contacts are ~12x softer than Princen's):
    # rounding differences grow ~10x per 50 steps and depend on the CPU XLA compiles for
    # (measured, largest |Δx| at 200 / 300 steps: AMD EPYC 7e-10 at 400; Intel Xeon soft
    # sphere 9.6e-12 / 4.3e-10, Hertz 3.5e-12 / 1.7e-9), so 200: ~100x inside the tolerance
    "soft sphere": ({"material.law": "soft_sphere"}, [0], 1e-9, 200),
    "hertz": ({"material.law": "soft_sphere", "material.exponent": 2.5}, [2], 1e-9, 200),
    "fire alpha_start 0.1": ({"run.fire_alpha_start": 0.1}, [0], 1e-9),
}


@pytest.mark.parametrize("case", list(TRAJECTORIES))
def test_the_same_600_step_trajectory(case):
    """600 FIRE steps compressing a bidisperse N = 128 packing at p̂ = 1e-2 from its dilute
    random start (lists re-pruned and rebuilt on each engine's own schedule): positions and
    box agree to 1e-9 between the jax and numba engines (sums round differently; FIRE is not
    chaotic over this stretch), and they moved."""
    over, seeds, tol, *steps = TRAJECTORIES[case]
    steps = steps[0] if steps else 600
    scene = jamjax.Scene.preset("bidisperse").updated(
        {"particles.n": 128, "state.pressure_Pa": 100.0, "run.pairs": "cell_list", **over})
    problem, s0, box0, params = _start(scene, seeds)
    out = []
    for engine in (JaxEngine(problem), NumbaEngine(problem)):
        state = engine.run(engine.start(s0, box0, params.radii, params), steps)
        assert list(engine.report(state).steps) == [steps] * len(seeds)
        out.append(engine.positions(state))
    (s_j, b_j), (s_n, b_n) = out
    d = np.mod(s_n - s_j + 0.5, 1.0) - 0.5
    np.testing.assert_allclose(d * b_j[:, None, :], 0.0, atol=tol)
    np.testing.assert_allclose(b_n, b_j, rtol=tol / 10)
    assert float(np.max(np.abs(b_n - box0))) > 1e-3
    if over.get("state.box") == "orthorhombic":
        assert float(np.ptp(b_n[0])) > 1e-6                      # and not isotropically


def test_fire_alpha_start_reaches_both_engines():
    """run.fire_alpha_start is FIRE's mixing after a restart on both engines (the trajectory
    case above ties them to each other): 600 steps with 0.1 leave the packing elsewhere than
    with the default 0.25, on each engine."""
    scene = jamjax.Scene.preset("bidisperse").updated(
        {"particles.n": 128, "state.pressure_Pa": 100.0, "run.pairs": "cell_list"})
    for cls in (JaxEngine, NumbaEngine):
        out = []
        for a0 in (0.25, 0.1):
            problem, s0, box0, params = _start(scene.updated({"run.fire_alpha_start": a0}), [0])
            assert problem.fire.a_start == a0
            engine = cls(problem)
            out.append(engine.positions(engine.run(engine.start(s0, box0, params.radii, params),
                                                   600)))
        (s_a, b_a), (s_b, b_b) = out
        d = np.mod(s_b - s_a + 0.5, 1.0) - 0.5
        assert float(np.max(np.abs(d * b_a[:, None, :]))) > 1e-3, cls.__name__


def test_the_tuned_skin_leaves_the_trajectory_to_the_bit(monkeypatch):
    """The numba engine narrows its inner list's skin as the droplets slow down (re-pruning
    early, between ``run`` calls): 4 000 FIRE steps of the N = 128 packing, in chunks, give
    the same positions and box to the bit as with the skin held at ``ListSpec.skin``, and the
    tuned list ends narrower and shorter."""
    scene = jamjax.Scene.preset("bidisperse").updated(
        {"particles.n": 128, "state.pressure_Pa": 100.0, "run.pairs": "cell_list"})
    problem, s0, box0, params = _start(scene, [0])
    out = {}
    for tuned in (True, False):
        if not tuned:
            monkeypatch.setattr(numba_backend, "MIN_SKIN", problem.pairs.skin)
        engine = NumbaEngine(problem)
        state = engine.start(s0, box0, params.radii, params)
        for _ in range(8):
            state = engine.run(state, 500)
        assert list(engine.report(state).steps) == [4000]
        n_pairs = int(np.sum(state[0].inner[0] < problem.n))
        out[tuned] = (*engine.positions(state), state[0].skin, n_pairs)
    (s_t, b_t, skin_t, pairs_t), (s_f, b_f, skin_f, pairs_f) = out[True], out[False]
    np.testing.assert_array_equal(s_t, s_f)
    np.testing.assert_array_equal(b_t, b_f)
    assert skin_f == problem.pairs.skin and skin_t <= 0.5 * skin_f and pairs_t < pairs_f


THREADED = {   # overrides: the shapes the threaded passes compile for (and a column's walls)
    "bidisperse": {"particles.n": 300, "state.pressure_Pa": 10.0},
    "column": {"particles.n": 200, "run.max_steps": 3000},
}


THREADED_BLOCK = 16    # the sums' blocks at these N (SUM_BLOCK's 128 would leave 2-3 blocks)


@pytest.fixture(scope="module")
def threaded_jams():
    """Each THREADED scene jammed on one thread (the serial kernels, summing by blocks as
    from THREADS_MIN_N), by jamjax.jam; and with one running sum (the kernels below
    THREADS_MIN_N)."""
    out = {}
    for name, over in THREADED.items():
        preset = "centrifuge" if name == "column" else "bidisperse"
        scene = jamjax.Scene.preset(preset).updated({**over, "run.backend": "numba"})
        with warnings.catch_warnings(), pytest.MonkeyPatch.context() as mp:
            warnings.simplefilter("ignore", jamjax.JamWarning)     # the column's step cap
            plain = jamjax.jam(scene, progress=False)
            mp.setattr(numba_backend, "THREADS_MIN_N", 0)
            mp.setattr(numba_backend, "SUM_BLOCK", THREADED_BLOCK)
            out[name] = (scene, jamjax.jam(scene, progress=False), plain)
    return out


@pytest.mark.filterwarnings("ignore::jamjax.JamWarning")     # the column's step cap
@pytest.mark.parametrize("case", list(THREADED))
def test_threads_give_the_same_packing_to_the_bit(case, threaded_jams, monkeypatch):
    """run.threads = 2 steps the packing with the numba kernels' threaded passes: the whole
    jam (N = 300 at 10 Pa, a continuation of two stages; a column of 200 for 3 000 steps)
    takes the same steps to the same positions and box, to the bit, as one thread — and so
    do the decompositions of other thread counts (1, 3 and 13 chunks of droplets). Bitwise,
    not 1e-12: a jam of 10⁴ FIRE steps is chaotic, so a last-bit difference in any sum would
    grow into another packing. numba's thread count is the caller's again afterwards. The
    blocks' order of the sums is a different order from one running sum's (the packing is
    another, but as converged)."""
    import numba

    monkeypatch.setattr(numba_backend, "THREADS_MIN_N", 0)    # the threaded passes at N = 300
    monkeypatch.setattr(numba_backend, "SUM_BLOCK", THREADED_BLOCK)
    scene, ref, plain = threaded_jams[case]
    assert plain.converged == ref.converged
    assert not np.array_equal(plain.positions, ref.positions)
    if ref.converged:   # the blocks' sums meet the criteria as the analysis (NumPy) measures
        from jamjax.observables import net_force_residual, pressure
        assert float(np.max(net_force_residual(ref))) < 1e-7
        assert abs(pressure(ref) / ref.pressure_target - 1.0) < 1e-7
    before = numba.get_num_threads()
    for chunks in (4, 0.5, 1.5, 6.5):                         # x 2 threads: 8, 1, 3, 13 chunks
        monkeypatch.setattr(numba_backend, "CHUNKS_PER_THREAD", chunks)
        got = jamjax.jam(scene.updated({"run.threads": 2}), progress=False)
        assert got.steps == ref.steps and got.converged == ref.converged, chunks
        np.testing.assert_array_equal(got.positions, ref.positions)
        np.testing.assert_array_equal(got.box, ref.box)
        assert got.energy == ref.energy
    assert numba.get_num_threads() == before
    assert ref.steps > 2000


def test_bad_thread_counts_are_one_line_naming_the_field(tmp_path, capsys):
    """run.threads must be a whole number >= 1: the scene says so in one line, and the CLI's
    --threads exits 2 with that line."""
    from jamjax.apps import cli

    for bad in (0, -2, 1.5, "two"):
        with pytest.raises(jamjax.SceneError, match=r"^run\.threads = .*: ") as err:
            jamjax.Scene.preset("bidisperse").updated({"run.threads": bad})
        assert "\n" not in str(err.value)
    assert cli.main(["jam", "bidisperse", "--threads", "0", "--out", str(tmp_path / "o")]) == 2
    line = capsys.readouterr().err.strip()
    assert line.startswith("jamjax: error: run.threads = 0") and "\n" not in line


def test_the_same_column_trajectory():
    """A column (walls, body force, fixed box) of 200 droplets: 600 steps agree to 1e-9."""
    scene = jamjax.Scene.preset("centrifuge").updated({"particles.n": 200})
    st = setup(scene, 0)
    problem = problem_of(scene, st)
    params = Params(np.zeros(1), np.ones(1), np.full(1, 1e-30), np.full(1, dt_max(1.0, 1e-3)),
                    np.full(1, 10**8), st.radii, np.zeros(1), np.ones(1))
    out = []
    for engine in (JaxEngine(problem), NumbaEngine(problem)):
        state = engine.run(engine.start(st.s0[None], st.box0[None], st.radii, params), 600)
        out.append(engine.positions(state)[0] * st.box0)
    np.testing.assert_allclose(out[1], out[0], atol=1e-9)
    assert float(np.max(np.abs(out[0] - st.s0[None] * st.box0))) > 0.1


@pytest.fixture(scope="module")
def ensembles():
    """Bidisperse N = 96 at 30 Pa (p̂ ≈ 3e-3: a two-stage continuation), 4 seeds, each backend."""
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": 96, "state.pressure_Pa": 30.0})
    return {b: jamjax.ensemble(scene, 4, backend=b, progress=False) for b in ("jax", "numba")}


def test_converged_statistics_over_seeds_agree(ensembles):
    """Both engines converge every seed to the criteria; the mean φ over the seeds agrees to
    0.002 and the mean Z (no rattlers) to 0.03 (most seeds end in the very same packing; a
    tight last stage can take a seed to a neighbouring minimum)."""
    stats = {}
    for b, ens in ensembles.items():
        assert ens.converged.all() and {p.backend for p in ens} == {b}
        assert all(abs(obs.pressure(p) / p.pressure_target - 1) < 1e-8 for p in ens)
        assert all(np.max(obs.net_force_residual(p)) < 1e-8 for p in ens)
        stats[b] = (np.mean([obs.volume_fraction(p) for p in ens]),
                    np.mean([obs.coordination(p) for p in ens]))
    assert abs(stats["jax"][0] - stats["numba"][0]) < 0.002
    assert abs(stats["jax"][1] - stats["numba"][1]) < 0.03


def test_an_ensemble_replica_is_its_jam(ensembles):
    """A replica's trajectory does not depend on its batch: on the numba engine each replica of
    an ensemble is exactly the packing ``jam`` gives for its seed."""
    ens = ensembles["numba"]
    alone = jamjax.jam(ens[2].scene, 2, backend="numba", progress=False)
    assert alone.steps == ens[2].steps
    np.testing.assert_array_equal(alone.positions, ens[2].positions)


def test_auto_picks_numba_on_cpu_where_the_scene_allows(x64):
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": 64})
    problem = problem_of(scene, setup(scene, 0))
    assert resolve_backend("auto", problem, np.float64) == "numba"
    assert resolve_backend("auto", problem, np.float32) == "jax"          # numba: float64 only
    damped = problem.__class__(**{**problem.__dict__, "integrator": "damped_md"})
    assert resolve_backend("auto", damped, np.float64) == "jax"
    assert resolve_backend("jax", problem, np.float64) == "jax"
    with pytest.raises(ValueError, match="float64 only"):
        resolve_backend("numba", problem, np.float32)
    with pytest.raises(ValueError, match="'auto', 'jax', 'numba'"):
        resolve_backend("fortran", problem, np.float64)


def test_an_unusable_backend_is_one_line_naming_the_field():
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": 64})
    with pytest.raises(jamjax.SceneError, match=r"run.backend = 'gpu': must be one of"):
        scene.updated({"run.backend": "gpu"})
    f32 = scene.updated({"run.precision": "float32", "run.tolerance": 1e-3,
                         "state.pressure_Pa": 500.0, "run.backend": "numba"})
    with pytest.raises(jamjax.SceneError) as err:
        jamjax.jam(f32, progress=False)
    assert "run.backend = 'numba'" in str(err.value) and "float64 only" in str(err.value)
    assert "\n" not in str(err.value)
