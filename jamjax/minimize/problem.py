"""What a minimisation is, independent of the engine that runs it.

A :class:`Problem` is the static structure (changing it recompiles): droplet count, dimension,
the box's degrees of freedom, the pair lists' sizes, which terms exist beyond the contacts, the
integrator. :class:`Params` are the traced per-replica parameters (changing them does not).

Degrees of freedom of one replica, mass-weighted so that FIRE sees unit masses:

    pos = s · L_ref                 (N, d)  fractional positions scaled to a length
    box = M ln(L / L_ref)           (0,), (1,) isotropic or (d,) orthorhombic,  M = √(c V_ref)

with L_ref the box at the start of the stage. Their generalised forces are
−∂H/∂pos = F_i L/L_ref (≈ the real force on droplet i) and −∂H/∂box = ``law.box_force``/M;
they vanish exactly at force balance and P = Π.

A box given as a matrix (``Problem.tilted``: a triclinic box, ``physics.box``) is deformed as
H = T H_ref, with pos = H_ref s and r = T pos, so −∂H/∂pos = Tᵀ F_i. T is the identity (a
fixed box), e^{x/M} I (``isotropic``: the shape, and with it a shear strain xy/Ly, kept) or,
for ``triclinic``, upper-triangular with T_aa = e^{x_aa/M} and T_ab = x_ab/M (a < b; d(d+1)/2
coordinates in ``box.upper_indices``' order). With the virial tensor W,
−∂H/∂T = (W − Π V I) T⁻ᵀ: its upper triangle vanishes only where W = Π V I, an isotropic
stress, and on the diagonal of a diagonal T it is ``law.box_force``.

Convergence: max_i |F_i| / ⟨f⟩ < tol (⟨f⟩ the mean contact force) and |P/Π − 1| < tol (a
triclinic box also max_ab |σ_ab − P δ_ab| / Π < tol: the deviatoric stress below Π tol); at fixed
volume only the first, and a state whose mean contact force falls below ``UNJAMMED_FORCE``
(σ⟨R⟩) is converged and unjammed. A replica also stops on a non-finite force (diverged) or its
step cap.
"""

from __future__ import annotations

import dataclasses
from enum import IntEnum
from typing import Any, NamedTuple

from ..neighbors.lists import ListSpec
from ..physics.law import LAWS
from ..physics.walls import ColumnTerms

__all__ = ["Status", "Params", "Problem", "FireConfig", "UNJAMMED_FORCE", "box_mass", "BOX_DOFS",
           "INTEGRATORS", "residuals"]

UNJAMMED_FORCE = 1e-12
BOX_DOFS = ("none", "isotropic", "orthorhombic", "triclinic")
INTEGRATORS = ("fire", "damped_md")


class FireConfig(NamedTuple):
    """FIRE 2.0 constants (Guénolé 2020, Table 1, with dt_start = dt_max / 10). Bitzek's
    n_delay = 5, a_start = 0.1 (jax-md's defaults) made no consistent difference here
    (benchmarks/studies/fire_tuning.py, docs/minimizer.md)."""

    n_delay: int = 20
    f_inc: float = 1.1
    f_dec: float = 0.5
    a_start: float = 0.25
    f_a: float = 0.99
    dt_start_fraction: float = 0.1
    dt_min_fraction: float = 0.002
    max_step: float = 0.1        # largest droplet displacement per step (reduced length)
    max_box_step: float = 0.01   # largest change of ln L per step


class Status(IntEnum):
    RUNNING = 0
    CONVERGED = 1
    DIVERGED = 2
    STEP_CAP = 3
    STALLED = 4     # set by the stage loop: no progress at the precision's resolution floor


class Params(NamedTuple):
    """Per-replica parameters, each (B,) (``radii``: (), (N,) or (B, N)); NumPy on the host,
    device arrays inside an engine (reduced units)."""

    pressure: Any       # target p̂ (ignored at fixed volume)
    alpha: Any          # force-law exponent
    tol: Any            # convergence tolerance (relative force residual)
    dt_max: Any         # FIRE's largest time step
    max_steps: Any      # int step cap of this stage
    radii: Any          # () equal droplets, (N,) shared, or (B, N)
    force_tol: Any      # alternatively converged when max|F| < this (absolute; 0: unused)
    pressure_tol: Any   # |P/Π − 1| tolerance


def box_mass(c, volume_ref):
    """M = √(c V_ref) of the box coordinate M ln(L/L_ref). The box mode's stiffness is
    d² V B / M² (B the bulk modulus, O(1) in σ/⟨R⟩ even at jamming), the droplets' ~π z:
    M² = c V keeps the two comparable at every N (M² ∝ N L² made the box too stiff for FIRE at
    N = 64, or too slow at N = 2000)."""
    return (c * volume_ref) ** 0.5


@dataclasses.dataclass(frozen=True)
class Problem:
    """Static structure of a minimisation (hashable; changing it recompiles).

    Attributes:
      n, dim: droplets and dimension.
      box_dof: ``"none"`` (fixed volume), ``"isotropic"``, ``"orthorhombic"`` or
        ``"triclinic"`` (the box's shape relaxes too).
      pairs: the pair lists (``neighbors.lists.ListSpec``).
      column: a column's walls and body force, else None (not built at all).
      integrator: ``"fire"`` or ``"damped_md"`` (Newtonian dynamics with Stokes drag).
      drag: damped_md's reduced drag of a droplet of radius ⟨R⟩ (mass 1).
      fire: FIRE's constants.
      box_mass: c in M = √(c V_ref).
      law: the contact law, ``"princen"`` or ``"soft_sphere"`` (``physics.law``).
      tilted: the box is an upper-triangular matrix (d, d), not side lengths (d,); implied by
        ``"triclinic"``, and allowed with ``"none"`` and ``"isotropic"`` (a sheared box at
        fixed volume or at fixed pressure with its shape kept).
    """

    n: int
    dim: int
    box_dof: str
    pairs: ListSpec
    column: ColumnTerms | None = None
    integrator: str = "fire"
    drag: float = 0.0
    fire: FireConfig = FireConfig()
    box_mass: float = 0.35
    law: str = "princen"
    tilted: bool = False

    def __post_init__(self):
        if self.box_dof == "triclinic" and not self.tilted:
            object.__setattr__(self, "tilted", True)
        if self.law not in LAWS:
            raise ValueError(f"law = {self.law!r}: one of {', '.join(LAWS)}")
        if self.law != "princen" and self.column is not None:
            raise ValueError("a column's walls follow Princen's law; law = 'soft_sphere' is for "
                             "periodic boxes")
        if self.box_dof not in BOX_DOFS:
            raise ValueError(f"box_dof = {self.box_dof!r}: one of {', '.join(BOX_DOFS)}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator = {self.integrator!r}: one of {', '.join(INTEGRATORS)}")
        if self.tilted and (self.box_dof == "orthorhombic" or self.column is not None):
            raise ValueError("a box matrix (tilted) relaxes as 'none', 'isotropic' or "
                             "'triclinic', and is not a column's")

    @property
    def n_box(self) -> int:
        """Number of box coordinates: 0, 1 (isotropic), d (orthorhombic) or d(d+1)/2
        (triclinic)."""
        return {"none": 0, "isotropic": 1, "orthorhombic": self.dim,
                "triclinic": self.dim * (self.dim + 1) // 2}[self.box_dof]

    @property
    def terms(self) -> tuple[str, ...]:
        """The terms this problem builds: contact forces always; the box degree of freedom only
        at fixed pressure; mass and drag only for damped dynamics; body force and walls only
        for a column. A term not listed is not in the compiled program at all."""
        out = ["contacts"]
        if self.n_box:
            out.append(f"box ({self.box_dof})")
        if self.integrator == "damped_md":
            out += ["mass", "drag"]
        if self.column is not None:
            out += ["body force", "walls"]
        return tuple(out)


def residuals(max_force, mean_force, n_contacts, pressure, target, n_box, xp, deviatoric=None):
    """(force residual max|F|/⟨f⟩, pressure residual |P/Π − 1|) of states, in the array module
    ``xp`` (NumPy on the host, jax.numpy in the JAX engine). No contacts: 0 if nothing moves a
    droplet, else infinite. ``deviatoric``: a triclinic box's largest |σ_ab − P δ_ab|, then the
    pressure residual is max_ab |σ_ab/Π − δ_ab|."""
    res_f = xp.where(n_contacts > 0, max_force / xp.maximum(mean_force, 1e-300),
                     xp.where(max_force > 0, xp.inf, 0.0))
    res_p = xp.abs(pressure / target - 1.0) if n_box else xp.zeros_like(res_f)
    if deviatoric is not None:
        res_p = xp.maximum(res_p, deviatoric / target)
    return res_f, res_p
