"""Mechanics of a packing: its Hessian, vibrational modes, elastic constants and moduli.

The network: the droplets that are not rattlers (``observables.rattlers``: fewer than d + 1
contacts, removed iteratively) and the contacts between them; rattlers carry no stress and
are left out, as is usual (O'Hern, Silbert, Liu & Nagel, PRE 68, 011306, 2003). All droplets
have unit mass, so a mode's frequency is ω = √λ for the Hessian eigenvalue λ (reduced units:
stiffness σ, or ε/⟨R⟩² for the soft sphere).

Each contact c between droplets i and j, with branch vector b = r_j − r_i, has an energy
u_c(b) — the contact law of ``jamjax.physics`` (``pairs.pair_energy``), differentiated by JAX:
g_c = ∂u/∂b and K_c = ∂²u/∂b∂b = k n nᵀ − (f/r)(I − n nᵀ), with k = df/dδ the contact
stiffness, f the force and n = b/r. The Hessian of U over the droplet positions has the blocks
H_ij = −K_c, H_ii = Σ_c K_c: dense for small packings, a ``scipy.sparse`` matrix from the
contact list otherwise.

**Elastic constants**, in the convention of jax-md's ``elasticity.athermal_moduli``: positions
and box are deformed by F = I + γ ε with symmetric ε, the droplets relax (non-affinely), and

    U(γ)/V₀ = U₀/V₀ + γ s⁰_ij ε_ij + ½ γ² C_ijkl ε_ij ε_kl + …,

    C_ijkl = (1/V₀) [ Σ_c K_c,ik b_j b_l  −  Ξ_ijᵀ H⁺ Ξ_kl ],    symmetrised in (i, j), (k, l),

with Ξ_ij = ∂²U/∂r ∂ε_ij the force that the affine strain puts on the droplets
(Ξ_ij on j from contact c: δ_jα g_i + K_αi b_j, minus that on i). H⁺ is the inverse of the
network Hessian on the space orthogonal to its d global translations (Ξ has no component
along them); other zero modes mean a network that is not rigid, which ``modes`` counts.
C is in the packing's stress unit (σ/⟨R⟩; ε/⟨R⟩³ for the soft sphere); ``units.pressure_Pa``
converts it. Its major and minor symmetries are exact.

**Stability under stress.** C is the expansion of the energy; a packing under a pre-stress τ
(Cauchy, tension positive: τ = −σ with σ = ``observables.stress_tensor``) is stable to a strain
when the Wallace (Birch) tensor

    W_ijkl = C_ijkl + ¼ (τ_ik δ_jl + τ_il δ_jk + τ_jk δ_il + τ_jl δ_ik) − ½ (τ_ij δ_kl + δ_ij τ_kl)

is positive on it (``wallace``; Wallace, *Thermodynamics of Crystals*, 1972; Wang, Yip et al.,
PRB 52, 12627 (1995)): its Hessian of the enthalpy U + Π V at fixed Π, per unit volume, for an
isotropic τ = −Π. A fluid at pressure p has C_xyxy = p/2 but W_xyxy = 0. The slope of the
shear stress in simple shear (x displaced ∝ y, fixed volume, the droplets relaxed) is
G_xy = C_xyxy − ¾ σ_yy + ¼ σ_xx (``simple_shear_modulus``): C_xyxy − p/2 at an isotropic
stress, the initial slope that ``jamjax.shear`` measures.

**Bulk and shear moduli** (``isotropic_moduli``, jax-md's ``extract_isotropic_moduli``):
B = C_iijj / d² (the response to the dilation ε = I/d) and the orientation-averaged
G = (C_ijij − C_iijj/d) / ((d − 1)(d + 2)) (for an isotropic C = λ δδ + μ (δδ + δδ), B = λ + 2μ/d
and G = μ). In this energy convention a packing under pressure p has B = −V dp/dV − p (d − 1)/d;
near jamming p ≪ B and the two agree.
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import observables as obs
from ._x64 import x64
from .physics import box as boxes
from .physics import law
from .physics.pairs import pair_energy, pair_force, pair_geometry
from .results import Packing

__all__ = ["Network", "network", "contact_blocks", "hessian", "Modes", "modes",
           "density_of_states", "onset_frequency", "elastic_constants", "IsotropicModuli",
           "isotropic_moduli", "mandel", "wallace", "simple_shear_modulus", "Moduli", "moduli",
           "ModuliGradients", "moduli_and_gradients", "summary", "DENSE_MAX_DOF"]

DENSE_MAX_DOF = 3000        # method = "auto": dense linear algebra up to this many N·d
ZERO_MODE_TOL = 1e-9        # an eigenvalue below this × the largest is a zero mode


# --------------------------------------------------------------------------- the network


class Network(NamedTuple):
    """The mechanical network of a packing (rattlers removed), reduced units."""

    keep: np.ndarray       # (N,) bool: droplets in the network
    index: np.ndarray      # (N,) int: a droplet's place among the kept ones, −1 for rattlers
    i: np.ndarray          # (C,) network index of each contact's first droplet
    j: np.ndarray          # (C,) ... and its second
    branch: np.ndarray     # (C, d) b = r_j − r_i (minimum image)
    grad: np.ndarray       # (C, d) g = ∂u/∂b
    stiffness: np.ndarray  # (C, d, d) K = ∂²u/∂b∂b
    volume: float

    @property
    def n(self) -> int:
        return int(np.sum(self.keep))

    @property
    def dim(self) -> int:
        return int(self.branch.shape[1])

    @property
    def n_dof(self) -> int:
        return self.n * self.dim


def _law_scale(p: Packing, i, j):
    """Per-contact (contact distance σ_ij, the law's length scale)."""
    contact = p.radii[i] + p.radii[j]
    return contact, law.length_scale(p.contacts.reduced_radius, contact, p.law)


@functools.partial(jax.jit, static_argnames="law_name")
def _blocks(branch, contact, scale, alpha, law_name):
    def u(b, c, s):
        return pair_energy(c - jnp.sqrt(jnp.sum(b * b)), s, alpha, law_name)

    g = jax.vmap(jax.grad(u))(branch, contact, scale)
    k = jax.vmap(jax.hessian(u))(branch, contact, scale)
    return g, k


@x64
def contact_blocks(branch, contact, scale, alpha, law_name: str = "princen"):
    """(g (C, d), K (C, d, d)): gradient and Hessian of each contact's energy in its branch
    vector, by autodiff of ``physics.pairs.pair_energy`` (reduced units, ε = 1)."""
    branch = jnp.asarray(branch, jnp.float64).reshape(-1, np.shape(branch)[-1])
    shape = branch.shape[:1]
    g, k = _blocks(branch, jnp.broadcast_to(jnp.asarray(contact, jnp.float64), shape),
                   jnp.broadcast_to(jnp.asarray(scale, jnp.float64), shape),
                   jnp.asarray(alpha, jnp.float64), law_name)
    return np.asarray(g), np.asarray(k)


def network(p: Packing, *, rattlers: bool = False) -> Network:
    """The packing's network: the non-rattlers and their contacts, with each contact's g and K
    (``rattlers=True``: every droplet and every contact)."""
    c = p.contacts
    keep = np.ones(p.n, bool) if rattlers else ~obs.rattlers(p)
    if p.column is not None:
        raise ValueError("mechanics: a column's walls are not in the Hessian; use a periodic box")
    index = np.full(p.n, -1, np.int64)
    index[keep] = np.arange(int(np.sum(keep)))
    sel = keep[c.i] & keep[c.j]
    contact, scale = _law_scale(p, c.i, c.j)
    d = p.dim
    if np.any(sel):
        g, k = contact_blocks(c.branch[sel], contact[sel], scale[sel], p.alpha, p.law)
    else:
        g, k = np.zeros((0, d)), np.zeros((0, d, d))
    return Network(keep, index, index[c.i[sel]], index[c.j[sel]], c.branch[sel], g * p.epsilon,
                   k * p.epsilon, p.volume)


# --------------------------------------------------------------------------- the Hessian


def _coo(i, j, K, d: int, xp=np):
    """(rows, cols, values) of the Hessian blocks of contacts (i, j) with stiffness K (C, d, d):
    H_ii, H_jj += K, H_ij, H_ji −= K (duplicates to be summed). ``xp``: numpy or jax.numpy."""
    a = xp.arange(d)
    rows, cols, vals = [], [], []
    for p_, q_, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
        r = p_[:, None, None] * d + a[None, :, None]
        c = q_[:, None, None] * d + a[None, None, :]
        rows.append(xp.broadcast_to(r, K.shape).ravel())
        cols.append(xp.broadcast_to(c, K.shape).ravel())
        vals.append((sign * K).ravel())
    return xp.concatenate(rows), xp.concatenate(cols), xp.concatenate(vals)


def _network_hessian(net: Network, sparse: bool):
    import scipy.sparse as sp

    rows, cols, vals = _coo(net.i, net.j, net.stiffness, net.dim)
    m = sp.coo_matrix((vals, (rows, cols)), shape=(net.n_dof, net.n_dof)).tocsr()
    return m if sparse else m.toarray()


def hessian(p: Packing, *, sparse: bool | None = None, rattlers: bool = True):
    """The Hessian ∂²U/∂r∂r of the packing, (N·d, N·d) in the order (droplet, axis): a dense
    ``numpy`` array when N·d ≤ ``DENSE_MAX_DOF`` (or ``sparse=False``), else a
    ``scipy.sparse.csr_matrix`` built from the contact list. ``rattlers=False``: the network's
    (non-rattlers only, in their order)."""
    net = network(p, rattlers=rattlers)
    if sparse is None:
        sparse = net.n_dof > DENSE_MAX_DOF
    return _network_hessian(net, sparse)


# --------------------------------------------------------------------------- modes


class Modes(NamedTuple):
    """Vibrational modes of a packing's network (unit masses)."""

    eigenvalues: np.ndarray     # (M,) ascending, λ = ω², the d translations included
    vectors: np.ndarray | None  # (n·d, M) or None
    dim: int
    n_zero_modes: int           # zero (or negative: unstable) modes beyond the d translations
    n_rattlers: int
    n_dof: int                  # n·d of the network
    complete: bool              # every mode (dense), or only the lowest M (Krylov)

    @property
    def n_trivial(self) -> int:
        """The d translations and any other zero modes, at the start of ``eigenvalues``."""
        return int(min(self.eigenvalues.size, self.dim + self.n_zero_modes))

    @property
    def frequencies(self) -> np.ndarray:
        """ω = √λ of the non-trivial modes."""
        return np.sqrt(np.maximum(self.eigenvalues[self.n_trivial:], 0.0))


def _zero_count(lam, largest: float, dim: int) -> int:
    """Zero modes beyond the d translations: eigenvalues below ZERO_MODE_TOL × the largest,
    negative ones included (a state that is not a minimum: a compressed square lattice has 10
    at 6 × 6)."""
    return max(int(np.sum(lam < ZERO_MODE_TOL * largest)) - dim, 0)


def modes(p: Packing, *, k: int | None = None, vectors: bool = False,
          method: str = "auto") -> Modes:
    """The network's vibrational modes: all of them by a dense eigensolver (``method="dense"``,
    the default up to N·d = ``DENSE_MAX_DOF``), or the lowest ``k`` (default 100) by the
    Lanczos method (``scipy.sparse.linalg.eigsh``) in shift-invert mode about a small negative
    shift (``method="sparse"``)."""
    net = network(p)
    n_rattlers = int(p.n - net.n)
    dense = _dense(net, method)
    if net.n_dof == 0:
        return Modes(np.zeros(0), None, p.dim, 0, n_rattlers, 0, True)
    if dense:
        H = _network_hessian(net, sparse=False)
        if vectors:
            lam, vec = np.linalg.eigh(H)
        else:
            lam, vec = np.linalg.eigvalsh(H), None
        largest = float(lam[-1])
        complete = True
    else:
        import scipy.sparse as sp
        import scipy.sparse.linalg as sla

        H = _network_hessian(net, sparse=True)
        k = min(100 if k is None else int(k), net.n_dof - 2)
        largest = float(sla.eigsh(H, k=1, which="LA", return_eigenvectors=False, tol=1e-3)[0])
        shift = -1e-6 * largest
        lu = _splu(H - shift * sp.identity(net.n_dof, format="csr"))
        op = sla.LinearOperator(H.shape, matvec=lu.solve, dtype=np.float64)
        out = sla.eigsh(H, k=k, sigma=shift, OPinv=op, which="LM", return_eigenvectors=vectors)
        lam, vec = (out if vectors else (out, None))
        order = np.argsort(lam)
        lam = lam[order]
        vec = None if vec is None else vec[:, order]
        complete = False
    if k is not None and dense:
        lam = lam[:k]
        vec = None if vec is None else vec[:, :k]
    return Modes(lam, vec, p.dim, _zero_count(lam, largest, p.dim), n_rattlers, net.n_dof,
                 complete)


def density_of_states(frequencies, bins: int = 60):
    """D(ω): the histogram of the frequencies on logarithmic bins, normalised so that
    ∫ D dω = 1 over the modes given. Returns (bin centres, D)."""
    w = np.asarray(frequencies, np.float64)
    w = w[w > 0]
    if w.size == 0:
        return np.zeros(0), np.zeros(0)
    edges = np.geomspace(w.min(), w.max() * (1 + 1e-12), bins + 1)
    counts, _ = np.histogram(w, edges)
    return np.sqrt(edges[:-1] * edges[1:]), counts / (w.size * np.diff(edges))


def _knn_density(w, k: int):
    """D(ω_i) from the sorted frequencies: 2k / (M (ω_{i+k} − ω_{i−k})), the ends clipped."""
    m = w.size
    lo = np.clip(np.arange(m) - k, 0, m - 1)
    hi = np.clip(np.arange(m) + k, 0, m - 1)
    return (hi - lo) / (m * np.maximum(w[hi] - w[lo], 1e-300))


def onset_frequency(frequencies) -> float:
    """ω*: where the density of states, coming up from low frequencies, first reaches half of
    its plateau — the frequency below which a jammed packing has too few modes (ω* ∝ Δz,
    Silbert, Liu & Nagel, PRL 95, 098301, 2005). D(ω) is the nearest-neighbour estimate over
    2k = M/50 modes (``_knn_density``, its resolution follows the modes); the plateau is the
    median of D over the modes between the lowest fifth of the spectrum and D's maximum."""
    w = np.sort(np.asarray(frequencies, np.float64))
    w = w[w > 0]
    if w.size < 50:
        return float("nan")
    D = _knn_density(w, max(3, w.size // 100))
    peak = int(np.argmax(D))
    band = D[w.size // 5: max(peak, w.size // 5 + 1) + 1]
    plateau = float(np.median(band))
    above = np.nonzero(D >= 0.5 * plateau)[0]
    return float(w[above[0]]) if above.size else float("nan")


# --------------------------------------------------------------------------- elastic constants


def _dense(net: Network, method: str) -> bool:
    if method not in ("auto", "dense", "sparse"):
        raise ValueError(f"method = {method!r}: one of auto, dense, sparse")
    return method == "dense" or (method == "auto" and net.n_dof <= DENSE_MAX_DOF)


def _affine(K, g, b, i, j, n: int, xp=np):
    """(Born term (d, d, d, d), Ξ (n·d, d·d)) of contacts (i, j) with blocks K, g and branch
    vectors b, symmetrised in the strain's index pairs. ``xp``: numpy or jax.numpy."""
    d = b.shape[1]
    born = xp.einsum("kac,kb,kd->abcd", K, b, b)
    born = 0.25 * (born + born.transpose(1, 0, 2, 3) + born.transpose(0, 1, 3, 2)
                   + born.transpose(1, 0, 3, 2))
    # X[c, α, a, b] = δ_bα g_a + K_αa b_b: the force on droplet j of contact c per unit ε_ab
    X = xp.einsum("ba,kc->kbca", xp.eye(d), g) + xp.einsum("kac,kb->kacb", K, b)
    X = 0.5 * (X + X.transpose(0, 1, 3, 2))
    if xp is np:
        xi = np.zeros((n, d, d, d))
        np.add.at(xi, j, X)
        np.add.at(xi, i, -X)
    else:
        xi = xp.zeros((n, d, d, d), X.dtype).at[j].add(X).at[i].add(-X)
    return born, xi.reshape(n * d, d * d)


def _nonaffine(net: Network, xi, dense: bool):
    """u with H u = Ξ on the space orthogonal to the d translations (exact: Ξ ⟂ them)."""
    d, n = net.dim, net.n
    if n == 0:
        return np.zeros_like(xi)
    kbar = float(np.mean(np.trace(net.stiffness, axis1=1, axis2=2))) if len(net.i) else 1.0
    if dense:
        H = _network_hessian(net, sparse=False)
        T = np.tile(np.eye(d), (n, 1)) / math.sqrt(n)          # orthonormal translations
        return np.linalg.solve(H + kbar * (T @ T.T), xi)
    H = _network_hessian(net, sparse=True)
    keep = np.arange(d, n * d)                                  # droplet 0 pinned
    lu = _splu(H[keep][:, keep])
    u = np.zeros_like(xi)
    u[keep] = lu.solve(np.ascontiguousarray(xi[keep]))
    return u


def _splu(A):
    """SuperLU of a symmetric positive definite sparse matrix: the minimum-degree ordering of
    AᵀA + A and symmetric mode, no pivoting (at N = 16 000, once, by hand: 48 s and 2.5 GB
    against 178 s and 3.3 GB with the default COLAMD ordering)."""
    import scipy.sparse.linalg as sla

    return sla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                    options={"SymmetricMode": True})


def elastic_constants(p: Packing, *, method: str = "auto") -> np.ndarray:
    """C[i, j, k, l] (d, d, d, d) of the packing in its reduced stress unit (module docstring;
    multiply by ``p.units.pressure_Pa`` for Pa). ``method``: ``"dense"`` (``numpy.linalg``),
    ``"sparse"`` (``scipy.sparse``, droplet 0 pinned against translation, SuperLU: ``_splu``) or
    ``"auto"`` (dense up to N·d = ``DENSE_MAX_DOF``)."""
    net = network(p)
    d = net.dim
    born, xi = _affine(net.stiffness, net.grad, net.branch, net.i, net.j, net.n)
    u = _nonaffine(net, xi, _dense(net, method))
    relax = (xi.T @ u).reshape(d, d, d, d)
    C = (born - relax) / net.volume
    if not np.all(np.isfinite(C)):
        raise FloatingPointError("elastic_constants: the non-affine solve failed (the network's "
                                 "Hessian is singular beyond its translations: mechanics.modes)")
    low = float(np.linalg.eigvalsh(mandel(C))[0])
    if low < -1e-8 * float(np.abs(C).max()):
        warnings.warn(f"elastic_constants: C has a negative eigenvalue ({low:.3g} in Mandel form): "
                      "the packing is unstable to that strain (a small packing jammed at "
                      "isotropic pressure can be; or its network is not rigid: mechanics.modes)",
                      RuntimeWarning, stacklevel=2)
    return C


class IsotropicModuli(NamedTuple):
    """Orientation-averaged moduli of C (jax-md's ``extract_isotropic_moduli``)."""

    bulk: float          # B = C_iijj / d²
    shear: float         # G = (C_ijij − C_iijj/d) / ((d − 1)(d + 2))
    longitudinal: float  # M = B + 2 (d − 1) G / d
    young: float         # E
    poisson: float       # ν


def _bg(C, xp=np):
    d = C.shape[0]
    iijj = xp.einsum("iijj->", C)
    ijij = xp.einsum("ijij->", C)
    return iijj / d**2, (ijij - iijj / d) / ((d - 1) * (d + 2))


def mandel(C) -> np.ndarray:
    """C (d, d, d, d) as the symmetric (d(d+1)/2)² Mandel matrix (pairs 00, 11, (22,) then the
    off-diagonal pairs with weight √2): its eigenvalues are the stiffnesses of the strain
    eigenmodes, all positive for a packing stable to every small deformation (a small packing
    jammed at fixed isotropic pressure can be unstable to shear: Dagois-Bohy et al., PRL 109,
    095703, 2012)."""
    C = np.asarray(C, np.float64)
    d = C.shape[0]
    pairs = [(a, a) for a in range(d)] + [(a, b) for a in range(d) for b in range(a + 1, d)]
    w = np.array([1.0 if a == b else math.sqrt(2.0) for a, b in pairs])
    M = np.array([[C[a, b, c, e] for c, e in pairs] for a, b in pairs])
    return M * w[:, None] * w[None, :]


def wallace(C, stress, xp=np):
    """The Wallace tensor W (d, d, d, d) of elastic constants C under the stress ``stress``
    (d, d), positive in compression as ``observables.stress_tensor`` (module docstring): the
    stiffness that decides stability under a pre-stress; its Mandel form's smallest eigenvalue
    is negative when some strain lowers the enthalpy. Symmetrised in (i, j), (k, l) and the
    two pairs. ``xp``: numpy or jax.numpy."""
    d = C.shape[0]
    tau = -xp.asarray(stress)
    eye = xp.eye(d, dtype=C.dtype)
    T = 0.25 * (xp.einsum("ik,jl->ijkl", tau, eye) + xp.einsum("il,jk->ijkl", tau, eye)
                + xp.einsum("jk,il->ijkl", tau, eye) + xp.einsum("jl,ik->ijkl", tau, eye))
    S = 0.5 * (xp.einsum("ij,kl->ijkl", tau, eye) + xp.einsum("ij,kl->ijkl", eye, tau))
    return C + T - S


def simple_shear_modulus(C, stress, plane=(0, 1)):
    """dτ_xy/dγ of simple shear in ``plane`` = (x, y) (x displaced by γ y, fixed volume, the
    droplets relaxed): C_xyxy − ¾ σ_yy + ¼ σ_xx, with σ the stress, positive in compression
    (module docstring); jax.numpy arrays work too."""
    x, y = plane
    return C[x, y, x, y] - 0.75 * stress[y, y] + 0.25 * stress[x, x]


def isotropic_moduli(C) -> IsotropicModuli:
    """B, G and the moduli that follow from them, for C (d, d, d, d) in 2D or 3D."""
    C = np.asarray(C, np.float64)
    d = C.shape[0]
    B, G = (float(x) for x in _bg(C))
    if d == 2:
        return IsotropicModuli(B, G, B + G, 4 * B * G / (B + G), (B - G) / (B + G))
    return IsotropicModuli(B, G, B + 4 * G / 3, 9 * B * G / (3 * B + G),
                           (3 * B - 2 * G) / (2 * (3 * B + G)))


class Moduli(NamedTuple):
    """Elastic constants and moduli of a packing, reduced and in Pa."""

    C: np.ndarray                # (d, d, d, d), reduced stress unit
    bulk: float                  # B, reduced
    shear: float                 # G, reduced
    bulk_Pa: float
    shear_Pa: float


def moduli(p: Packing, *, method: str = "auto") -> Moduli:
    """``elastic_constants`` and its B and G, reduced and in pascals."""
    C = elastic_constants(p, method=method)
    iso = isotropic_moduli(C)
    unit = p.units.pressure_Pa
    return Moduli(C, iso.bulk, iso.shear, iso.bulk * unit, iso.shear * unit)


# --------------------------------------------------------------------------- gradients


def _moduli_jax(s, box, radii, alpha, pairs, keep, law_name: str):
    """(B, G) of a configuration in JAX, dense (``elastic_constants``' formulas): differentiable
    in positions, box and α. ``pairs`` (2, C) the contacts, ``keep`` (N,) 1 for network droplets
    (rattlers: 0; their rows are decoupled by a unit diagonal)."""
    return _bg(_elastic_jax(s, box, radii, alpha, pairs, keep, law_name), jnp)


def _elastic_jax(s, box, radii, alpha, pairs, keep, law_name: str):
    """C (d, d, d, d) of a configuration in JAX, dense (``_moduli_jax``)."""
    n, d = s.shape
    geo = pair_geometry(s, box, radii, pairs)
    i, j = pairs[0], pairs[1]
    w = (keep[i] * keep[j] * (geo.delta > 0)).astype(s.dtype)

    def u(b, c, sc):
        return pair_energy(c - jnp.sqrt(jnp.sum(b * b)), sc, alpha, law_name)

    contact = jnp.broadcast_to(geo.contact, geo.delta.shape)
    scale = jnp.broadcast_to(geo.scale(law_name), geo.delta.shape)
    b = -geo.dr                                            # r_j − r_i
    g = jax.vmap(jax.grad(u))(b, contact, scale) * w[:, None]
    K = jax.vmap(jax.hessian(u))(b, contact, scale) * w[:, None, None]
    born, xi = _affine(K, g, b, i, j, n, jnp)
    rows, cols, vals = _coo(i, j, K, d, jnp)
    H = jnp.zeros((n * d, n * d), s.dtype).at[rows, cols].add(vals)
    alive = jnp.repeat(keep.astype(s.dtype), d)
    kbar = jnp.sum(jnp.trace(K, axis1=1, axis2=2)) / jnp.maximum(jnp.sum(w), 1.0)
    T = (jnp.tile(jnp.eye(d, dtype=s.dtype), (n, 1)) * alive[:, None]
         / jnp.sqrt(jnp.maximum(jnp.sum(keep), 1.0)))
    H = H + kbar * (T @ T.T) + jnp.diag(1.0 - alive)
    u_na = jnp.linalg.solve(H, xi)
    return (born - (xi.T @ u_na).reshape(d, d, d, d)) / boxes.volume(box, jnp)


def _stress_jax(s, box, radii, alpha, pairs, law_name: str):
    """σ (d, d) of a configuration in JAX (positive in compression, ``observables``)."""
    geo = pair_geometry(s, box, radii, pairs)
    f = pair_force(geo.delta, geo.scale(law_name), alpha, law_name=law_name)
    inv_r = jnp.where(geo.r > 0, 1.0 / jnp.where(geo.r > 0, geo.r, 1.0), 0.0)
    fvec = (f * inv_r)[:, None] * geo.dr
    return jnp.einsum("pa,pb->ab", geo.dr, fvec) / boxes.volume(box, jnp)


class ModuliGradients(NamedTuple):
    """B and G of a packing and their total derivatives in α through the jammed state
    (reduced units; for the soft sphere α = a − 1, so d/dα = d/da)."""

    bulk: float
    shear: float
    dbulk_dalpha: float
    dshear_dalpha: float
    residual: float       # the larger relative CG residual of the two adjoint solves


@x64
def moduli_and_gradients(p: Packing) -> ModuliGradients:
    """B, G and dB/dα, dG/dα by implicit differentiation at the packing's minimum
    (``jamjax.grad.implicit_grad``: at fixed pressure the box responds to α too). Dense: for
    packings up to a few hundred droplets."""
    from .grad.implicit import implicit_grad, stationary_point

    st = stationary_point(p)
    keep = jnp.asarray(~obs.rattlers(p), jnp.float64)

    def observable(k):
        def fn(st_, y, alpha):
            s, box = st_.unpack(y)
            return _moduli_jax(s, box, st_.radii, alpha, st_.pairs, keep, st_.law)[k]
        return fn

    B, dB, info_b = implicit_grad(st, observable(0))
    G, dG, info_g = implicit_grad(st, observable(1))
    return ModuliGradients(float(B), float(G), float(dB), float(dG),
                           max(info_b["residual"], info_g["residual"]))


# --------------------------------------------------------------------------- summary

MODES_DENSE_MAX_DOF = 6000   # summary: every mode up to this N·d (N = 2000 in 3D: ~35 s)
MODES_LOWEST = 300           # ... else the lowest this many, by Lanczos


def summary(p: Packing) -> tuple[dict, Modes]:
    """The mechanics entries of summary.json (``output.mechanics = true``) and the modes for
    modes.png: bulk_modulus_Pa, shear_modulus_Pa (``isotropic_moduli``), n_zero_modes (beyond
    the d translations), the reduced moduli, C in Pa, the smallest Mandel eigenvalues of C
    and of the Wallace tensor (``wallace``: negative, the packing is unstable to that strain),
    ω* (``onset_frequency``, reduced; only from a complete spectrum) and the time it took."""
    import time

    t0 = time.perf_counter()
    m = moduli(p)
    every = p.n * p.dim <= MODES_DENSE_MAX_DOF
    md = modes(p, method="dense" if every else "sparse", k=None if every else MODES_LOWEST)
    unit = p.units.pressure_Pa
    w = md.frequencies
    entries = {
        "bulk_modulus_Pa": m.bulk_Pa,
        "shear_modulus_Pa": m.shear_Pa,
        "n_zero_modes": md.n_zero_modes,
        "elastic_min_eigenvalue_Pa": float(np.linalg.eigvalsh(mandel(m.C))[0]) * unit,
        "stability_min_eigenvalue_Pa": float(np.linalg.eigvalsh(
            mandel(wallace(m.C, obs.stress_tensor(p))))[0]) * unit,
        "bulk_modulus_reduced": m.bulk,
        "shear_modulus_reduced": m.shear,
        "elastic_constants_Pa": (m.C * unit).tolist(),
        "modes_complete": md.complete,
        "n_modes": int(md.eigenvalues.size),
        "lowest_frequency_reduced": float(w[0]) if w.size else None,
        "omega_star_reduced": onset_frequency(w) if md.complete else None,
        "mechanics_wall_s": time.perf_counter() - t0,
    }
    return entries, md
