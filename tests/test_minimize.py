"""FIRE reaches known minima; convergence, step caps and determinism are reported honestly."""


import numpy as np
import pytest
from scipy import optimize

import jamjax
import jamjax.observables as obs

SIGMA = 9.8e-3


def fcc(cells: int, a: float):
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    grid = np.stack(np.meshgrid(*[np.arange(cells)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return ((grid[:, None, :] + basis[None]) * a).reshape(-1, 3), cells * a


def fcc_overlap_at_pressure(p_hat, alpha):
    """δ of an FCC crystal of unit spheres at reduced pressure p̂: 12 contacts each,
    r = 2 − δ, V/N = r³/√2, P = 2 f r / (V/N) = 2√2 f / r² with f = (π δ)^α."""
    g = lambda d: 2 * np.sqrt(2) * (np.pi * d) ** alpha / (2 - d) ** 2 - p_hat  # noqa: E731
    return optimize.brentq(g, 1e-12, 0.5, xtol=1e-15)


def scene(n, **state):
    return jamjax.Scene.from_dict({
        "particles": {"n": n, "distribution": "monodisperse", "radii_um": [1.0]},
        "material": {"interfacial_tension_N_per_m": SIGMA, "alpha": state.pop("alpha", 1.0)},
        "state": state,
        "run": {"tolerance": 1e-10, "pairs": "dense"},
    }, name="fcc")


@pytest.mark.parametrize("alpha", [1.0, 1.5])
def test_fixed_pressure_fire_recovers_the_fcc_crystal(alpha):
    p_hat = 2e-3
    pressure_Pa = p_hat * SIGMA / 1e-6
    delta = fcc_overlap_at_pressure(p_hat, alpha)
    r = 2 - delta
    a = np.sqrt(2) * r
    pos, L = fcc(3, a)
    rng = np.random.default_rng(1)
    start = pos + rng.normal(scale=0.03, size=pos.shape)
    p = jamjax.relax(scene(len(pos), pressure_Pa=pressure_Pa, alpha=alpha), start, 1.04 * L, 1.0)
    assert p.converged, p.status
    assert abs(obs.pressure(p) / p_hat - 1) < 1e-9
    assert p.box[0] == pytest.approx(L, rel=1e-9)
    np.testing.assert_array_equal(obs.contact_numbers(p), 12)
    np.testing.assert_allclose(p.contacts.overlap, delta, rtol=1e-8)
    assert np.max(obs.net_force_residual(p)) < 1e-9
    assert obs.stress_anisotropy(p) < 1e-8


def test_fixed_volume_fire_relaxes_a_perturbed_crystal():
    a = 1.95 * np.sqrt(2)
    pos, L = fcc(3, a)
    n = len(pos)
    phi = n * 4 / 3 * np.pi / L**3
    rng = np.random.default_rng(2)
    p = jamjax.relax(scene(n, volume_fraction=phi), pos + rng.normal(scale=0.03, size=pos.shape), L, 1.0)
    assert p.converged, p.status
    np.testing.assert_allclose(p.contacts.overlap, 2 - a / np.sqrt(2), rtol=1e-8)
    # energy of the perfect crystal: 6 contacts per droplet, U = π δ²/2 each
    assert p.energy == pytest.approx(n * 6 * np.pi * (2 - a / np.sqrt(2)) ** 2 / 2, rel=1e-9)


@pytest.fixture(scope="module")
def small_jammed():
    s = jamjax.Scene.preset("bidisperse").updated({
        "particles.n": 96, "state.pressure_Pa": 30.0, "run.tolerance": 1e-9})
    return s, jamjax.jam(s, progress=False)


def test_random_start_jams_at_the_target_pressure(small_jammed):
    s, p = small_jammed
    assert p.converged, p.status
    assert obs.pressure(p) / p.pressure_target - 1 == pytest.approx(0, abs=1e-9)
    # the paper's own check: forces on every droplet balance
    assert np.max(obs.net_force_residual(p)) < 1e-9
    # a jammed packing is at least isostatic (2d(N'-1)/N' with the box as one extra d.o.f.)
    n_alive = int(np.sum(~obs.rattlers(p)))
    assert obs.coordination(p) >= 2 * 3 * (n_alive - 1) / n_alive
    assert 0.6 < obs.volume_fraction(p) < 0.7
    # two stages: p̂ = 1e-2 then the target
    assert len(p.history) == 2 and p.history[-1]["status"] == "converged"


def test_same_seed_same_packing_bit_for_bit(small_jammed):
    s, p = small_jammed
    again = jamjax.jam(s, progress=False)
    np.testing.assert_array_equal(again.positions, p.positions)
    np.testing.assert_array_equal(again.box, p.box)
    assert again.steps == p.steps
    other = jamjax.jam(s, 1, progress=False)
    assert not np.array_equal(other.positions, p.positions)


def test_step_cap_is_reported_not_hidden(small_jammed):
    s, _ = small_jammed
    with pytest.warns(jamjax.JamWarning, match="step cap"):
        p = jamjax.jam(s.updated({"run.max_steps": 50}), progress=False)
    assert not p.converged
    assert "step cap" in p.status and p.steps == 50


def test_morton_order_is_a_local_permutation():
    from jamjax.neighbors.cells import morton_order

    rng = np.random.default_rng(0)
    s = rng.random((4000, 3))
    order = morton_order(s)
    assert sorted(order.tolist()) == list(range(4000))
    # consecutive labels are about one mean spacing (4000^(-1/3) = 0.063) apart; random labels
    # are ~0.66 apart
    step = np.linalg.norm(np.diff(s[order], axis=0), axis=1)
    assert np.median(step) < 1.5 * 4000 ** (-1 / 3)
    assert np.median(np.linalg.norm(np.diff(s, axis=0), axis=1)) > 0.5
    assert np.all(morton_order(s[:, :2])[:5] == morton_order(s[:, :2])[:5])    # 2D, deterministic


def test_spatial_sort_returns_the_callers_order():
    """A large replica is minimised with its droplets relabelled in Morton order (the numba
    engine); the result comes back in the caller's order: 400 steps of the same protocol with
    and without the relabelling (forced on at N = 128) give the same positions to 1e-8 (sums
    round otherwise)."""
    from jamjax.backends.numba import NumbaEngine
    from jamjax.protocols import schedule
    from jamjax.protocols.driver import minimise
    from jamjax.protocols.setup import problem_of, setup

    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": 128, "run.pairs": "cell_list",
                                                       "run.max_steps": 400})
    st = setup(scene, 0)
    problem = problem_of(scene, st)
    sched = [schedule.schedule_of(scene, st.units.reduced_pressure(10.0))]
    out = [minimise(NumbaEngine(problem, sort_min_n=k), sched, st.s0[None], st.box0[None],
                    st.radii, np.float64, label="t", progress=False) for k in (10**9, 0)]
    ref, got = out
    assert list(got.steps) == list(ref.steps) == [400]
    d = np.mod(got.s - ref.s + 0.5, 1.0) - 0.5
    np.testing.assert_allclose(d * ref.box[:, None, :], 0.0, atol=1e-8 * float(np.max(ref.box)))
    np.testing.assert_allclose(got.box, ref.box, rtol=1e-10)


@pytest.mark.parametrize("seed", [0, 2**40 + 3, "key"])
def test_random_start_is_the_eager_draw(seed):
    """The start is drawn in one compiled call (``protocols.setup.draw``); its numbers are
    exactly those of eager PRNGKey, split and uniform (in x64), for an integer seed and a key."""
    import jax
    import jax.numpy as jnp

    from jamjax.protocols.setup import draw

    scene = jamjax.load_scene("bidisperse", jamjax.parse_overrides(["particles.n=40"]))
    with jax.enable_x64(True):
        key = jax.random.PRNGKey(7 if seed == "key" else seed)
        k_radii, k_pos = jax.random.split(key)
        expected = np.asarray(jax.random.uniform(k_pos, (40, 3), dtype=jnp.float64))
    kr, s, got_seed = draw(scene, key if seed == "key" else seed)
    assert got_seed == (None if seed == "key" else seed)
    np.testing.assert_array_equal(np.asarray(s), expected)
    np.testing.assert_array_equal(np.asarray(kr), np.asarray(k_radii))
    if seed != "key":   # the public form: the same start in µm
        start = jamjax.random_start(scene, seed)
        ell = float(np.mean(start.radii_um))
        np.testing.assert_allclose(start.positions_um / start.box_um, expected, rtol=1e-15)
        assert start.seed == seed and start.box_um.shape == (3,) and ell == pytest.approx(1.0)


def test_the_soft_sphere_continuation_starts_at_princens_overlap():
    """The soft sphere's pressure continuation starts where its typical overlap is a Princen
    droplet's at p̂ = 1e-2 (same α), not at the same p̂: 8.0e-4 for the harmonic law."""
    from jamjax.physics import law
    from jamjax.protocols import schedule

    for alpha in (1.0, 1.5):
        start = schedule.continuation_start(alpha, "soft_sphere")
        assert law.typical_overlap(3.3 * start, alpha, "soft_sphere") == pytest.approx(
            law.typical_overlap(3.3e-2, alpha, "princen"), rel=1e-12)
    assert schedule.continuation_start(1.0, "soft_sphere") == pytest.approx(1e-2 / (4 * np.pi))
    assert schedule.continuation_start(1.25, "princen") == schedule.CONTINUATION_START
    scene = jamjax.load_scene("bidisperse", {"material.law": "soft_sphere"})
    stages = schedule.schedule_of(scene, 1e-5).stages
    assert stages[0][0] == pytest.approx(1e-2 / (4 * np.pi)) and stages[-1] == (1e-5, 1e-8)


def test_damped_md_drag_uses_the_soft_spheres_energy_unit():
    """damped_md's reduced drag γ̂ = 6πη⟨R⟩ t₀/m₀ with t₀ = √(m₀/σ): for the soft sphere σ is
    ε/⟨R⟩² (the energy unit), so 4x the ε halves γ̂; at the default ε = σ⟨R⟩² it is Princen's."""
    from jamjax.protocols.schedule import md_drag

    princen = jamjax.load_scene("bidisperse")
    soft = princen.updated({"material.law": "soft_sphere"})
    stiff = soft.updated({"material.energy_J": 4 * 9.8e-3 * 1e-12})
    assert md_drag(soft, 1.0) == pytest.approx(md_drag(princen, 1.0), rel=1e-14)
    assert md_drag(stiff, 1.0) == pytest.approx(md_drag(princen, 1.0) / 2, rel=1e-12)


def _watch(residuals, floor, chunk=1000):
    """Feed one replica's residual, sampled every ``chunk`` steps, to the stage loop's stall
    rule; the step at which it first calls the replica stalled (None: never)."""
    from jamjax.protocols.driver import stall_watch
    best, since = np.full(1, np.inf), np.zeros(1, np.int64)
    for k, r in enumerate(residuals, start=1):
        best, since, stalled = stall_watch(best, since, [r], [k * chunk], [floor])
        if stalled[0]:
            return k * chunk
    return None


def test_the_stall_rule_waits_out_a_rearrangement():
    """``stall_watch`` (driver.STALL_STEPS = 20 000): a residual hovering within a factor 3 of
    the resolution floor is stalled 20 000 steps after its last 2x progress; one still halving
    every 5 000 steps, hovering far above the floor, or creeping down at 10x the floor (as an
    N = 8 000 last stage at p̂ = 1e-5 does for 250 000 steps before it converges: docs §3), is
    not. A rearrangement near the floor (the residual back up at 1e-3, then 200 000 steps back
    down) is not a stall either: the window starts again once the residual is back within 10x
    of its best."""
    from jamjax.protocols.driver import STALL_STEPS
    floor = 1e-9
    hover = [3e-9, 2.5e-9] * 40
    assert _watch([1e-3, 1e-5, 1e-7] + hover, floor) == 4000 + STALL_STEPS + 1000   # 2x last at 4000
    assert _watch(1e-2 * 0.5 ** (np.arange(60) / 5), floor) is None
    assert _watch([1e-3] * 200, floor) is None                     # far above the floor
    creep = list(1.6e-8 * 0.962 ** (np.arange(400) / 20))          # 10x the floor, -4 % / 20 000
    assert _watch([1e-3, 1e-5] + creep, floor) is None             # (the old factor 30: stalled)
    away = list(np.geomspace(1e-3, 5e-8, 200))                     # rearranging, then back
    got = _watch([1e-3, 1e-7, 3e-9] + away + hover, floor)
    assert got == (3 + 200) * 1000 + STALL_STEPS + 1000, got        # the old rule: 24 000


def test_a_tolerance_at_the_floor_stops_as_stalled():
    """N = 128 at p̂ = 1e-7 (9.8e-4 Pa), run.tolerance 1.35e-8: float64's resolution floor is
    ~4e-8 there (overlaps ~1e-7 ⟨R⟩ known to eps·L), the scene is accepted (tolerance above a
    third of it) and the last stage hovers at the floor: the jam stops as 'stalled', with the
    residual it reached, long before its step cap."""
    scene = jamjax.Scene.preset("bidisperse").updated(
        {"particles.n": 128, "state.pressure_Pa": 9.8e-4, "run.tolerance": 1.35e-8,
         "run.max_steps": 300_000})
    with pytest.warns(UserWarning, match="stalled at force residual"):
        p = jamjax.jam(scene, progress=False)
    assert not p.converged and "stalled" in p.status and p.steps < 150_000
    assert 1.35e-8 < float(np.max(obs.net_force_residual(p))) < 2e-7


def test_jam_to_another_codes_absolute_criteria():
    """jamjax.jam(force_tolerance=F, pressure_tolerance=p) stops the last stage where
    max_i |F_i| < F (σ⟨R⟩) and |P/Π − 1| < p — LAMMPS' ftol and its secant loop's pressure
    criterion — as the analysis of the packing confirms, sooner than the relative criterion
    alone (run.tolerance 1e-11) would have."""
    scene = jamjax.Scene.preset("bidisperse").updated(
        {"particles.n": 128, "state.pressure_Pa": 10.0, "run.tolerance": 1e-11,
         "run.backend": "numba"})
    strict = jamjax.jam(scene, progress=False)
    loose = jamjax.jam(scene, progress=False, force_tolerance=1e-10, pressure_tolerance=1e-5)
    assert strict.converged and loose.converged and loose.steps < strict.steps
    f = np.linalg.norm(obs.net_forces(loose), axis=-1)
    assert f.max() < 1e-10 and abs(obs.pressure(loose) / loose.pressure_target - 1) < 1e-5
    assert loose.force_residual > 1e-11        # the absolute criterion stopped it
    assert strict.force_residual < 1e-11
