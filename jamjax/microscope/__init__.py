"""A packing as a confocal microscope records it (Brujić et al. 2003, Sec. 2; SPEC §1).

The experiment did not see every contact of an infinite packing: it imaged a 76.3 × 76.3 ×
23.6 µm volume (256 × 256 × 64 voxels of 0.30 × 0.30 × 0.37 µm) 30 µm below the sample's upper
surface, located droplet centres and radii by Fourier filtering (sub-voxel accuracy), found the
contact facets by an intensity threshold, took forces from the Princen formula f = σ A / R̃ on
the measured areas and radii, and fitted a histogram. :func:`observe` does the same to a
simulated packing, so that the comparison with the paper's n = 0.9 is like for like:

* **the imaging volume** — a box of ``volume_um`` at ``origin_um`` (periodic packings; the
  position does not matter statistically) or with its top ``depth_um`` below the free surface
  (column scenes). Along an axis where the packing's box is not larger than the volume, the
  whole box is seen (periodic, nothing cut there).
* **droplets seen** — those whose centre lies in the volume (their centre and radius are
  measured; a droplet cut by an edge with its centre outside is not located).
* **facets seen** — contacts of two droplets seen, the facet disc (radius a = √(A/π), normal
  along the line of centres) measured by its part inside the volume (``cut_facets``), kept when
  it covers at least ``detection_limit_voxels`` voxels: a plane of normal n̂ and area A crosses
  N_vox = A Σ_k v_k |n̂_k| / (v_x v_y v_z) voxels of sides v.
* **located centres** — each droplet seen is located with an error of ``centre_error_um`` per
  axis (its facets' directions carry it; the force balance uses them); the droplets wholly
  inside the volume by their measured centre and radius are those whose every facet can be
  seen (``Observation.balanced``).
* **errors** — on the area, the voxel grid's counting error sd = √(P h³ / 12) for a disc of
  perimeter P on a grid of spacing h = √(v_x v_y v_z / Σ_k v_k |n̂_k|) (the voxel's cross-section
  in the facet's plane, so a facet tilted towards the optical axis z is seen through the coarser
  axial voxel; each of the P/h boundary voxels adds an error uniform in ±h²/2), times
  ``area_error``, and a relative calibration error ``area_relative_error`` in quadrature; on
  each radius a normal error of ``radius_error_um``. The draws are fixed by ``seed`` (per
  contact pair and per droplet), so the same packing is always seen the same way.
* **forces** — ``princen``: f = σ A_m / R̃_m from the measured values (what the paper did; the
  apparent force whatever the packing's α); ``true``: the packing's law f = σ R̃ (A/R̃²)^α on
  them.
* **fits** — maximum likelihood (``jamjax.observables.fit_gamma``) and least squares on the
  histogram of f/⟨f⟩ as the paper fitted (``lsq_bins`` bins over [0, ``lsq_range_fbar``] f̄,
  density normalised by the number of forces, the normalised law P(f) = Γ(n + 1, f̄ = 1)
  fitted for n alone).
* **φ seen** — by image analysis on the voxel grid: the volume of the droplets inside the
  imaging volume over its volume, overlaps counted for both droplets (a real droplet deforms at
  constant volume, so this is the oil fraction its image shows), and the union of the spheres
  (``phi_seen_union``).

Presets: ``paper`` (the experiment's instrument) and ``ideal`` (the whole packing, every
force-bearing contact, exact true forces: it reproduces summary.json's fit). Any key can be
changed (``Microscope.updated``; ``--set microscope.key=value`` on the command line); a bad value
is refused in one line naming it.

Modules: ``settings`` (the ``Microscope`` and its presets), ``model`` (the measurement model,
written once for NumPy and jax.numpy, and the error draws), ``record`` (the imaging volume,
``observe`` and its fits).
"""

from .model import (_inside_fraction, area_sd, centre_draws, draws, measure, visible_fraction,
                    voxel_count)
from .record import (Observation, Window, candidates, facets, located, lsq_fit, observe,
                     seen_contacts, wholly_inside, window)
from .settings import FORCE_MODELS, MICROSCOPES, Microscope, load_microscope

__all__ = ["Microscope", "MICROSCOPES", "FORCE_MODELS", "Observation", "Window",
           "load_microscope", "observe", "window", "facets", "candidates", "measure",
           "visible_fraction", "voxel_count", "area_sd", "draws", "centre_draws", "seen_contacts",
           "located", "wholly_inside", "lsq_fit", "_inside_fraction"]
