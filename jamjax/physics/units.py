"""Units: scenes are physical, the simulation is reduced.

Internal length unit ℓ = ⟨R⟩ (number-mean droplet radius), force unit σℓ, energy unit σℓ²,
pressure (stress) unit σ/ℓ. The reduced pressure is p̂ = Π ℓ / σ.

Example: ⟨R⟩ = 1 µm, σ = 9.8e-3 N/m, Π = 1 Pa gives p̂ = 1.02e-4.

A soft-sphere packing (energy scale ε instead of a tension) has the energy unit ε, force unit
ε/ℓ and pressure unit ε/ℓ³ (``Units.from_energy``: ``sigma_N_per_m`` is then ε/ℓ²).
"""

from __future__ import annotations

import dataclasses

__all__ = ["Units"]


@dataclasses.dataclass(frozen=True)
class Units:
    """Conversion between reduced and SI units for one packing.

    Attributes:
      length_um: ℓ = ⟨R⟩ in µm.
      sigma_N_per_m: interfacial tension σ in N/m.
    """

    length_um: float
    sigma_N_per_m: float

    @property
    def length_m(self) -> float:
        return self.length_um * 1e-6

    @property
    def force_N(self) -> float:
        """One reduced force unit σℓ in newtons."""
        return self.sigma_N_per_m * self.length_m

    @property
    def energy_J(self) -> float:
        """One reduced energy unit σℓ² in joules."""
        return self.sigma_N_per_m * self.length_m**2

    @property
    def pressure_Pa(self) -> float:
        """One reduced pressure unit σ/ℓ in pascals."""
        return self.sigma_N_per_m / self.length_m

    @classmethod
    def from_energy(cls, length_um: float, energy_J: float) -> "Units":
        """Units whose energy unit is ``energy_J`` (the soft-sphere law's ε) at length ℓ."""
        return cls(length_um, energy_J / (length_um * 1e-6) ** 2)

    def reduced_pressure(self, pressure_Pa: float) -> float:
        """p̂ = Π ℓ / σ."""
        return pressure_Pa / self.pressure_Pa
