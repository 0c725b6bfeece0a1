"""The contact law and the other terms of the enthalpy, written once.

Plain arithmetic on scalars or arrays, so that one definition serves every engine: NumPy (the
analysis of a :class:`jamjax.Packing`), JAX (the reference backend: traced, vmapped,
differentiated; ``jamjax.physics.pairs`` adds the guards for δ ≤ 0) and numba (compiled into
the CPU engine's kernels, ``jamjax.backends.kernels``). Reduced units (``jamjax.Units``):
lengths in ⟨R⟩, forces in σ⟨R⟩, energies in σ⟨R⟩², pressures in σ/⟨R⟩.

Two droplets of radii R_i, R_j at distance r overlap by δ = R_i + R_j − r. With the reduced
radius R̃ = 2 R_i R_j / (R_i + R_j) the small-deformation contact disk has area A = π R̃ δ, and
the generalised Princen law (Princen at α = 1; Morse–Witten, Lacasse et al. for α > 1) is

    f = σ R̃ (A / R̃²)^α = σ R̃ (π δ / R̃)^α,      U = f δ / (α + 1),

so that at α = 1, f = π σ δ and U = π σ δ² / 2: a harmonic spring of stiffness πσ.

The soft-sphere law of the jamming literature (O'Hern, Silbert, Liu & Nagel, PRE 68, 011306,
2003) is U = (ε/a)(1 − r/σ_ij)^a for r < σ_ij = R_i + R_j (a = 2 harmonic, 5/2 Hertz). Its
force is f = (ε/σ_ij)(δ/σ_ij)^α with α = a − 1, so that U = f δ / (α + 1) as for Princen's
law: both laws are f ∝ δ^α, and the engines carry α for either. A soft-sphere scene takes ε as
its energy unit (reduced ε = 1; ``jamjax.Units.from_energy``), so f = (δ/σ_ij)^α / σ_ij.

A flat wall touches a droplet as its mirror image would (R̃ = R, overlap δ = 2 (R − h) for a
centre at distance h), with half the mirror pair's energy. A column's droplets carry a
buoyant weight w = Bo · v (Bo = Δρ g ⟨R⟩²/σ, v the droplet's volume), potential energy w z.
At fixed pressure Π the enthalpy H = U + Π V adds the box term.

Each function is a leaf (it calls no other), so that numba can compile it on its own; the
few that pick a law by its name (``length_scale``, ``law_force``, ``typical_overlap``) serve
NumPy and JAX, and the numba kernels branch on ``law_code`` instead.
"""

from __future__ import annotations

import math

__all__ = [
    "PI",
    "LAWS",
    "law_code",
    "reduced_radius",
    "contact_area",
    "overlap_force",
    "princen_force",
    "soft_sphere_force",
    "harmonic_force",
    "overlap_energy",
    "overlap_stiffness",
    "princen_overlap",
    "soft_sphere_overlap",
    "typical_overlap",
    "length_scale",
    "law_force",
    "sphere_volume",
    "wall_overlaps",
    "wall_energy",
    "buoyant_weight",
    "box_force",
    "virial_pressure",
]

PI = math.pi
LAWS = ("princen", "soft_sphere")


def law_code(law):
    """The integer the numba kernels use for a contact law's name (0 Princen, 1 soft sphere)."""
    return LAWS.index(law)


def reduced_radius(Ri, Rj):
    """R̃ = 2 R_i R_j / (R_i + R_j) (equal radii: R̃ = R)."""
    return 2.0 * Ri * Rj / (Ri + Rj)


def contact_area(delta, rt):
    """Contact (facet) area A = π R̃ δ of an overlap δ ≥ 0 (⟨R⟩²)."""
    return PI * rt * delta


def overlap_force(delta, rt, alpha):
    """Contact force f = R̃ (π δ / R̃)^α of an overlap δ > 0 (σ⟨R⟩)."""
    return rt * (PI * delta / rt) ** alpha


def princen_force(delta):
    """Princen's law, α = 1: f = π δ (σ⟨R⟩); equal to ``overlap_force(δ, R̃, 1)``."""
    return PI * delta


def soft_sphere_force(delta, contact, alpha):
    """Soft-sphere force f = (δ/σ_ij)^α / σ_ij of an overlap δ > 0 between droplets whose
    contact distance is σ_ij = R_i + R_j (ε/⟨R⟩; α = a − 1)."""
    return (delta / contact) ** alpha / contact


def harmonic_force(delta, contact):
    """The harmonic soft sphere, a = 2: f = δ / σ_ij²; equal to ``soft_sphere_force(δ, σ_ij, 1)``."""
    return delta / (contact * contact)


def princen_overlap(force, rt, alpha):
    """The overlap δ = R̃ (f/R̃)^(1/α) / π that carries the force f under Princen's law."""
    return rt * (force / rt) ** (1.0 / alpha) / PI


def soft_sphere_overlap(force, contact, alpha):
    """The overlap δ = σ_ij (f σ_ij)^(1/α) that carries the force f under the soft-sphere law."""
    return contact * (force * contact) ** (1.0 / alpha)


def overlap_stiffness(force, delta, alpha):
    """Contact stiffness k = df/dδ = d²U/dr² = α f / δ of an overlap δ > 0 carrying the force f
    (either law: f ∝ δ^α)."""
    return alpha * force / delta


def overlap_energy(force, delta, alpha):
    """Contact energy U = f δ / (α + 1) of an overlap δ ≥ 0 carrying the force f (σ⟨R⟩²):
    U = R̃² π^α (δ/R̃)^(α+1) / (α + 1)."""
    return force * delta / (alpha + 1.0)


def sphere_volume(radius, dim):
    """Volume 4/3 π R³ of a droplet (3D), or its area π R² (2D); ``dim`` is a Python int."""
    return PI * radius**2 if dim == 2 else 4.0 / 3.0 * PI * radius**3


def wall_overlaps(z, radius, height):
    """(bottom, top) mirror-image overlaps δ = 2 (R − h) of a droplet at height z between flat
    walls at 0 and ``height`` (negative when it does not touch)."""
    return 2.0 * (radius - z), 2.0 * (radius - (height - z))


def wall_energy(force, delta, alpha):
    """Energy of a wall contact: half the mirror pair's (``overlap_energy``), f δ / (2 (α + 1))."""
    return force * delta / (2.0 * (alpha + 1.0))


def buoyant_weight(bond, volume):
    """Buoyant weight w = Bo · v of a droplet of volume v (``sphere_volume``; σ⟨R⟩),
    Bo = Δρ g ⟨R⟩² / σ."""
    return bond * volume


def box_force(virial, n_axes, pressure, volume):
    """−∂H/∂ln L of a box coordinate that scales ``n_axes`` axes together, H = U + Π V:
    W − n_axes Π V with W the virial of those axes (Σ_a W_aa; −∂U/∂ln L_a = W_aa)."""
    return virial - n_axes * pressure * volume


def virial_pressure(virial_trace, dim, volume):
    """P = Σ_a W_aa / (d V) = −∂U/∂V (σ/⟨R⟩)."""
    return virial_trace / (dim * volume)


def typical_overlap(force, alpha, law="princen"):
    """The overlap that carries the force f between two droplets of radius ⟨R⟩ = 1 under the
    named law (R̃ = 1, σ_ij = 2): for time steps and precision floors, not per pair."""
    if law == "soft_sphere":
        return soft_sphere_overlap(force, 2.0, alpha)
    return princen_overlap(force, 1.0, alpha)


def length_scale(rt, contact, law="princen"):
    """A pair's length scale in the named law: R̃ (Princen) or σ_ij = R_i + R_j (soft sphere)."""
    return contact if law == "soft_sphere" else rt


def law_force(delta, scale, alpha, law="princen"):
    """The force of an overlap δ > 0 in the named law, ``scale`` its ``length_scale``."""
    if law == "soft_sphere":
        return soft_sphere_force(delta, scale, alpha)
    return overlap_force(delta, scale, alpha)
