"""The damped-dynamics protocol (the paper's): drag integrator, what it builds, and a packing."""

import math
import warnings

import jax.numpy as jnp
import numpy as np
import pytest

import jamjax
import jamjax.observables as obs
from jamjax.minimize import FireState, damped_step
from jamjax.protocols import schedule
from jamjax.protocols.setup import problem_of, setup


def test_damped_step_follows_the_damped_oscillator(x64):
    """m x'' = −k x − γ x' (underdamped, ζ = 0.25): the integrator tracks the exact solution
    x(t) = e^{−ζωt}(cos ω_d t + ζω/ω_d sin ω_d t) to O(dt)."""
    m, k, gamma, dt, steps = 2.0, 3.0, 1.2247, 1e-3, 4000
    w = math.sqrt(k / m)
    zeta = gamma / (2 * math.sqrt(k * m))
    wd = w * math.sqrt(1 - zeta**2)
    force = lambda x: ({"x": -k * x["x"]}, None)  # noqa: E731
    x0 = {"x": jnp.ones(1)}
    st = FireState(x0, {"x": jnp.zeros(1)}, force(x0)[0], None, 0.0, 0.0, 0, 0)
    no_clip = lambda dx: {"x": jnp.ones(1)}  # noqa: E731
    for _ in range(steps):
        st = damped_step(st, force, dt, no_clip, {"x": m}, {"x": gamma})
    t = dt * steps
    exact = math.exp(-zeta * w * t) * (math.cos(wd * t) + zeta * w / wd * math.sin(wd * t))
    assert abs(float(st.x["x"][0]) - exact) < 5e-3
    assert int(st.step) == steps


def test_drag_is_built_only_for_the_damped_protocol():
    """A FIRE scene builds the same static problem (so the same compiled code) whatever the
    viscosity and density say; only damped_md sets the drag integrator, with γ̂ from Stokes."""
    base = jamjax.Scene.preset("bidisperse").updated({"particles.n": 128})
    st = setup(base, 0)
    viscous = base.updated({"material.viscosity_Pa_s": 1.0, "material.density_kg_per_m3": 500.0})
    assert problem_of(base, st) == problem_of(viscous, st)
    assert problem_of(base, st).integrator == "fire"
    # water, 1 µm oil droplets: γ̂ = 6πηR / √(ρ 4/3 π R³ σ) ≈ 2.9
    g = schedule.md_drag(base, st.units.length_um)
    r = st.units.length_um * 1e-6
    assert g == pytest.approx(6 * math.pi * 1e-3 * r / math.sqrt(1e3 * 4 / 3 * math.pi * r**3 * 9.8e-3))
    assert 2.5 < g < 3.3


@pytest.mark.slow
def test_damped_md_reaches_a_static_packing_like_fires():
    """N = 64 at 10 Pa: strain cycles then the released box reach SPEC's criteria; φ within
    0.01 of FIRE's from the same start (protocols shift φ_J by ~0.01), contacts ≥ isostatic."""
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": 64, "state.pressure_Pa": 10.0})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jamjax.JamWarning)
        md = jamjax.jam(scene.updated({"run.protocol": "damped_md"}), 0, progress=False)
        fire = jamjax.jam(scene, 0, progress=False)
    assert md.converged, md.status
    assert md.protocol == "damped_md"
    assert abs(obs.pressure(md) / md.pressure_target - 1) < 1e-8
    assert np.max(obs.net_force_residual(md)) < 2e-8
    assert abs(obs.volume_fraction(md) - obs.volume_fraction(fire)) < 0.01
    legs = [h for h in md.history if h.get("status") == "strain leg"]
    assert [h["volume_fraction"] for h in legs] == list(schedule.MD_CYCLE)
    assert obs.coordination(md) >= 5.5
