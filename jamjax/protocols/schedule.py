"""The stages a replica goes through, and the time steps of its integrators.

Protocol ``fire`` (the default) at fixed pressure below p̂ = ``CONTINUATION_START`` is a
pressure continuation: jam at p̂ = 1e-2 (the soft sphere: at the same overlap,
``continuation_start``), then lower the target by at most ``STAGE_FACTOR`` per
stage, each stage warm-started from the last and converged to ``STAGE_TOLERANCE``, the last
one to ``run.tolerance``. (Preparation shifts φ_J by up to ~0.01 — Chaudhuri, Berthier &
Sastry, PRL 104, 165701 (2010) — so results say which protocol made them.)

Protocol ``damped_md`` (the paper's own): Newtonian dynamics of the droplets (mass ρ 4/3 π R³)
with Stokes drag 6πηR from the continuous phase; from the same random start, strain-controlled
compress/expand cycles at fixed volume below jamming (φ legs ``MD_CYCLE``, each in
``MD_LEG_INCREMENTS`` affine increments of ``MD_LEG_STEPS`` steps), then the box is released as
a damped piston at the target Π (the same continuation) until the static criteria hold.
"""

from __future__ import annotations

import math

import numpy as np

from ..scene import Scene
from ..physics import law
from .driver import Schedule

__all__ = ["schedule_of", "dt_max", "md_drag", "md_dt", "continuation_start",
           "CONTINUATION_START", "STAGE_FACTOR",
           "STAGE_TOLERANCE", "MD_CYCLE", "MD_LEG_INCREMENTS", "MD_LEG_STEPS"]

CONTINUATION_START = 1e-2     # p̂ of the first stage of a pressure continuation
STAGE_FACTOR = 10.0           # largest pressure ratio between stages
STAGE_TOLERANCE = 1e-3        # tolerance of the intermediate stages
MD_CYCLE = (0.55, 0.50, 0.60, 0.55, 0.62)  # damped_md: φ of the fixed-volume strain legs
MD_LEG_INCREMENTS = 5         # affine box increments per leg
MD_LEG_STEPS = 400            # damped steps after each increment


def typical_stiffness(alpha: float, pressure: float, law_name: str = "princen") -> float:
    """The contact stiffness k = df/dδ = α f/δ at the typical force ⟨f⟩ ≈ 3.3 p̂ of a packing at
    p̂ (Z ≈ 6, φ ≈ 0.64), δ = ``law.typical_overlap``: Princen's f = (π δ)^α gives
    k = α π ⟨f⟩^((α−1)/α); the harmonic soft sphere k = 1/4."""
    f = max(3.3 * pressure, 1e-12)
    return alpha * f / law.typical_overlap(f, alpha, law_name)


def dt_max(alpha: float, pressure: float, law_name: str = "princen") -> float:
    """FIRE's largest time step: 0.45/√k (``typical_stiffness``), capped at 1."""
    return min(1.0, 0.45 / math.sqrt(typical_stiffness(alpha, pressure, law_name)))


def continuation_start(alpha: float, law_name: str = "princen") -> float:
    """p̂ of a continuation's first stage: ``CONTINUATION_START`` for Princen droplets; for the
    soft sphere the p̂ whose typical overlap (``law.typical_overlap``) is that of a Princen
    droplet with the same α at ``CONTINUATION_START`` — the same compression, not the same
    number (the harmonic soft sphere is 4π softer: 8.0e-4, φ ≈ 0.66; starting it at 1e-2,
    φ = 0.77, left packings 0.008 denser and ~25 % softer in shear at p̂ = 1e-5
    (benchmarks/studies/soft_start.py),
    docs/mechanics.md)."""
    if law_name == "princen":
        return CONTINUATION_START
    delta = law.typical_overlap(3.3 * CONTINUATION_START, alpha, "princen")
    return law.soft_sphere_force(delta, 2.0, alpha) / 3.3


def schedule_of(scene: Scene, p_hat: float | None, *, continuation: bool = True) -> Schedule:
    """The stages of one replica at reduced pressure ``p_hat`` (module docstring); at fixed
    volume, or without ``continuation``, one stage at the scene's tolerance; a column, one
    fixed-volume stage with the time step of the stiffness half-way down."""
    tol = scene.run.tolerance
    alpha, name = scene.material.force_exponent, scene.material.law
    if scene.column:
        return Schedule(((0.0, tol),), alpha, scene.run.max_steps, (dt_max(alpha, p_hat),))
    if not scene.fixed_pressure:
        stages = [(0.0, tol)]
    elif not continuation or p_hat >= (start := continuation_start(alpha, name)):
        stages = [(p_hat, tol)]
    else:
        k = math.ceil(math.log(start / p_hat) / math.log(STAGE_FACTOR) - 1e-9)
        ps = np.geomspace(start, p_hat, k + 1)
        stages = [(float(p), max(tol, STAGE_TOLERANCE)) for p in ps[:-1]] + [(p_hat, tol)]
    dt = tuple(dt_max(alpha, p if scene.fixed_pressure else 1e-2, name) for p, _ in stages)
    return Schedule(tuple(stages), alpha, scene.run.max_steps, dt)


def md_drag(scene: Scene, mean_radius_um: float) -> float:
    """Reduced Stokes drag of a droplet of radius ⟨R⟩: γ̂ = 6πη⟨R⟩ t₀/m₀ with m₀ = ρ 4/3 π ⟨R⟩³
    and the time unit t₀ = √(m₀/σ) (mass m₀, force σ⟨R⟩, length ⟨R⟩; the soft sphere's force
    unit ε/⟨R⟩ in place of σ⟨R⟩). Water (1 mPa s) and
    1 µm oil droplets give γ̂ ≈ 2.9, near critical damping of a contact (2√π ≈ 3.5)."""
    m = scene.material
    r = mean_radius_um * 1e-6
    m0 = m.density_kg_per_m3 * 4.0 / 3.0 * math.pi * r**3
    tension = m.units(mean_radius_um).sigma_N_per_m   # σ, or a soft sphere's ε/⟨R⟩²
    return 6.0 * math.pi * m.viscosity_Pa_s * r / math.sqrt(m0 * tension)


def md_dt(alpha: float, pressure: float, r_min: float, law_name: str = "princen") -> float:
    """Time step of damped_md: 0.15 √(m_min/k) (the lightest droplet has m = r_min³): a droplet
    with ~12 contacts has ω ≈ √(24 k/m), and symplectic Euler needs dt < 2/ω ≈ 0.4 √(m/k)."""
    return 0.15 * math.sqrt(r_min**3 / typical_stiffness(alpha, pressure, law_name))
