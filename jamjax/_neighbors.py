"""Which pairs of droplets to evaluate: all pairs (small N) or a two-level neighbour list.

Two levels, because jax-md's neighbour-list build is expensive (about 17–20 ms for N = 2000 on
the 2-core CI machine, benchmarks/neighbor_build.py) while FIRE moves droplets enough to need a
fresh list every ~50–100 steps:

* the *outer* list is a jax-md ``partition.neighbor_list`` (OrderedSparse half list, fractional
  coordinates, box passed at every build, ``space.periodic_general``) with a wide skin; it is
  rebuilt rarely;
* the *inner* list, the one the force kernel loops over, keeps the outer pairs closer than
  R_i + R_j + skin (a narrow skin, and per pair, so a polydisperse packing does not pay for a
  cutoff sized for its largest droplets), compacted to a short fixed capacity. Re-pruning it
  costs about 1 % of an outer build.

We decide ourselves when to rebuild (jax-md's trigger looks only at droplet displacement and
misses pairs when the box shrinks, SPEC §5). A pair absent from a list built with skin w was at
least c_ij + w apart then; with ρ = min_a L_a / L_a(build) and m the largest displacement since,
it is now at least (c_ij + w) ρ − 2m apart. So a list still guarantees a margin

    margin = w ρ − c_max max(0, 1 − ρ) − 2 m,

the inner list is complete while its margin is > 0, and the inner list can be re-pruned from the
outer one while the outer margin is ≥ the inner skin.

Errors that need a new allocation (and a recompile: capacities are static shapes) are reported
as a nonzero ``PairList.error``. jax-md's error code is a uint8 bit mask; bit 8 ("malformed box")
is set even for valid boxes with fractional coordinates (an inverted check in 0.2.29), so only
bits 1|2|4 are read.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import _pairkernel
from ._energy import pair_geometry

__all__ = ["PairList", "PairSearch", "ERROR_JAXMD", "ERROR_CAPACITY", "NEEDS_OUTER"]

_JAXMD_ERROR_BITS = 1 | 2 | 4  # neighbour overflow | cell-list overflow | cell size too small
ERROR_JAXMD = 1     # jax-md's list overflowed or its cells are too small: reallocate
ERROR_CAPACITY = 2  # the inner list overflowed: reallocate
NEEDS_OUTER = 4     # not an error: the outer list must be rebuilt (see rebuild_lists)

SLOT_BRANCH_RATIO = 0.8   # inner lists are stepped over a prefix of length capacity · 0.8^k ...
SLOT_BRANCH_FLOOR = 0.4   # ... (rounded up to 64) down to 0.4 capacity (PairSearch.slot_sizes)


class PairList(NamedTuple):
    """One replica's pair lists (a pytree; batched along axis 0 in ensembles)."""

    idx: jax.Array          # (2, M) inner list, pairs i < j; N marks an empty slot
    ref_s: jax.Array        # (N, d) positions at the last inner build
    ref_box: jax.Array      # (d,) box at the last inner build
    outer_s: jax.Array      # (N, d) positions at the last outer build
    outer_box: jax.Array    # (d,) box at the last outer build
    error: jax.Array        # () int32: 0, or ERROR_* bits (reallocate before stepping)
    builds: jax.Array       # (2,) int32 inner and outer builds since allocation
    count: jax.Array        # () int32 pairs kept at the last inner build
    nbrs: Any               # outer list: HostPairs (host_outer), a jax-md NeighborList, or None
    #                         ("dense")


class HostPairs(NamedTuple):
    """The outer list when it is built on the host (``PairSearch.host_outer``): the pairs in
    range, i < j, padded with N (the field of a jax-md list the lists use)."""

    idx: jax.Array          # (2, P)


@dataclasses.dataclass(frozen=True)
class PairSearch:
    """Static description of the pair search (hashable; changing it recompiles).

    Attributes:
      method: ``"dense"`` (all N(N−1)/2 pairs, never rebuilt) or ``"cell_list"``.
      n, dim: droplet count and dimension.
      contact_max: largest contact distance 2 R_max (reduced).
      skin: inner-list skin (reduced length).
      outer_skin: outer (jax-md) list skin.
      headroom: the box may shrink to this fraction of its size at allocation before jax-md's
        cell grid is too fine and the lists are reallocated.
      capacity_factor: inner capacity over the pair count at allocation.
      host_outer: rebuild the outer list with a k-d tree on the host (see ``rebuild_lists``).
      slot_branch_min: inner lists of this capacity or more are stepped over the prefix in use
        (``slot_sizes``); smaller ones, where the extra compiled branches cost more than they
        save, over the whole list.
    """

    method: str
    n: int
    dim: int
    contact_max: float
    skin: float = 0.2
    outer_skin: float = 0.7
    headroom: float = 0.85
    capacity_factor: float = 1.25
    host_outer: bool = True
    slot_branch_min: int = 6000

    @property
    def jaxmd_cutoff(self) -> float:
        """Cutoff given to jax-md: the outer range, inflated by 1/headroom so that its cells
        stay large enough while the box shrinks (pruning restores the exact range)."""
        return (self.contact_max + self.outer_skin) / self.headroom

    # ------------------------------------------------------------------ allocation (Python)
    def allocate(self, s, box, radii, *, shrink: float = 1.0, slack: float = 1.0,
                 capacity: int | None = None) -> tuple[PairList, int]:
        """Fresh batched lists for positions ``s`` (B, N, d) and boxes ``box`` (B, d).

        Not jittable (it sets static capacities). The lists are sized as if the box were already
        ``shrink`` times its size (a packing still being compressed), with ``slack`` times the
        usual spare capacity (a random start that is still rearranging). Returns
        (lists, inner capacity).
        """
        # Host arithmetic, then a transfer each: an eager jnp op (jnp.asarray of a host array
        # too) costs a trace, a lowering and a cache load (~10 ms) in every process. np.mod is
        # jnp.mod (C fmod, then the sign fix).
        s = jax.device_put(np.mod(np.asarray(s), 1.0))
        B = s.shape[0]
        zeros = jax.device_put(np.zeros(B, np.int32))
        builds = jax.device_put(np.zeros((B, 2), np.int32))
        if self.method == "dense":
            i, j = np.triu_indices(self.n, 1)
            idx = jax.device_put(np.broadcast_to(np.stack([i, j]).astype(np.int32), (B, 2, i.size)))
            return PairList(idx, s, box, s, box, zeros, builds, zeros + i.size, None), int(i.size)
        sized_box = jax.device_put(np.asarray(box) * shrink)
        if self.host_outer:
            # The outer list comes from the host k-d tree (rebuild_lists): no jax-md list to
            # allocate (its eager, op-by-op allocation cost ~2 s per call, most of a warm CLI
            # run's overhead), and it holds the pairs in range, not jax-md's inflated cutoff
            # (~40 % of the slots at N = 2000, so a re-prune is ~1.4x cheaper).
            pairs = _host_pairs(self, s, sized_box)
            outer = _bucket(self.capacity_factor * slack * max(len(p) for p in pairs) + 16)
            nbrs = HostPairs(jax.device_put(np.full((B, 2, outer), self.n, np.int32)))
            pl = PairList(jax.device_put(np.zeros((B, 2, 1), np.int32)), s, box, s, box, zeros,
                          builds, zeros, nbrs)
            pl = _outer_host(self, s, sized_box, pl, pairs)
            return self._allocate_inner(s, box, radii, pl, shrink, slack, capacity)
        # Template: the replica with the smallest box has the coarsest fractional cells.
        t = int(jnp.argmin(jnp.min(sized_box, axis=1)))
        neighbor_fn = _neighbor_fn(self)
        extra = 0
        while True:
            with warnings.catch_warnings():
                # jax-md 0.2.29's allocate scatters int64 into int32 (a FutureWarning in jax 0.10)
                warnings.filterwarnings("ignore", "scatter inputs have incompatible types",
                                        FutureWarning)
                nbrs0 = neighbor_fn.allocate(s[t], box=sized_box[t], extra_capacity=extra)
            nbrs0 = _canonical(self, nbrs0, slack)
            nbrs = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + x.shape), nbrs0)
            pl = PairList(jnp.zeros((B, 2, 1), jnp.int32), s, box, s, box, zeros, builds, zeros,
                          nbrs)
            pl = _outer_batched(self, s, sized_box, pl)
            if not bool(jnp.any(pl.error)):
                break
            extra = max(2 * extra, 2)
        return self._allocate_inner(s, box, radii, pl, shrink, slack, capacity)

    def _allocate_inner(self, s, box, radii, pl, shrink, slack, capacity):
        """Size the inner list from the outer one (built at ``shrink`` · box) and build both
        at (s, box)."""
        in_r = 0 if jnp.ndim(radii) > 1 else None
        B = s.shape[0]
        if capacity is None:
            counts = _count_in_range(s, jax.device_put(np.asarray(box) * shrink), radii, pl.nbrs.idx,
                                     self.skin, in_r)
            capacity = _bucket(self.capacity_factor * slack * int(np.max(np.asarray(counts))) + 16)
        pl = pl._replace(idx=jax.device_put(np.zeros((B, 2, capacity), np.int32)),
                         builds=jax.device_put(np.zeros((B, 2), np.int32)))
        pl = self.rebuild_lists(s, box, radii, pl)
        if bool(np.any(np.asarray(pl.error))):
            return self.allocate(s, box, radii, shrink=shrink, slack=slack,
                                 capacity=_bucket(1.5 * capacity))
        return pl, capacity

    def slot_sizes(self, capacity: int) -> tuple[int, ...]:
        """The list lengths the force kernel may loop over, longest first (static).

        The inner list keeps its pairs in its first ``count`` slots and is sized with room to
        spare (1.25–1.6x the pairs at allocation, more after a violent start), and an empty
        slot costs the kernel as much as a pair (XLA:CPU gathers and scatter-adds over the whole
        array). So from ``slot_branch_min`` slots the runner steps with the shortest prefix
        ``idx[:, :m]`` that holds every listed pair, m one of these, chosen afresh at every
        re-prune (a ``lax.switch`` around the inner loop: no recompile, no per-step cost).
        benchmarks/step_profile.py, docs/performance.md §6."""
        if self.method == "dense" or capacity < self.slot_branch_min:
            return (capacity,)
        sizes = {capacity}
        m = float(capacity)
        while m * SLOT_BRANCH_RATIO >= SLOT_BRANCH_FLOOR * capacity:
            m *= SLOT_BRANCH_RATIO
            sizes.add(int(math.ceil(m / 64.0)) * 64)
        return tuple(sorted(sizes, reverse=True))

    def oversized(self, pl: PairList, capacity: int) -> bool:
        """True when the inner list is much larger than needed (after a violent start)."""
        return self.method != "dense" and capacity > 1.5 * int(np.max(np.asarray(pl.count))) + 64

    # ------------------------------------------------------------------ in the loop (jittable)
    def rebuild_lists(self, s, box, radii, pl: PairList) -> PairList:
        """Rebuild the outer and inner lists of a batch at fixed capacity (Python level, jitted
        pieces). Clears NEEDS_OUTER; other error bits mean: reallocate.

        With ``host_outer`` (the default) the outer pairs come from a periodic k-d tree on the
        host (scipy's cKDTree, ~2 ms at N = 2000) written into the jax-md list's index array;
        jax-md's own build (``host_outer=False``) costs ~20–40 ms at N = 2000 on this CPU, and a
        random start needs one every ~40 steps (benchmarks/lammps_peer.py, docs/performance.md).
        """
        in_r = 0 if jnp.ndim(radii) > 1 else None
        pl = pl._replace(error=jax.device_put(np.asarray(pl.error) & ~NEEDS_OUTER))
        if self.host_outer and self.method != "dense":
            pl = _outer_host(self, s, box, pl)
        else:
            pl = _outer_batched(self, s, box, pl)
        return _prune_batched(self, s, box, radii, pl, in_r)

    def margin(self, s, box, ref_s, ref_box, skin):
        """Guaranteed distance beyond contact of every pair missing from a list (module doc)."""
        ds = s - ref_s
        ds = ds - jnp.round(ds)
        m = jnp.sqrt(jnp.max(jnp.sum((ds * box) ** 2, axis=-1)))
        rho = jnp.min(box / ref_box)
        return skin * rho - self.contact_max * jnp.maximum(0.0, 1.0 - rho) - 2.0 * m

    def is_complete(self, s, box, pl: PairList):
        """True while no pair outside the inner list can have come into contact."""
        if self.method == "dense":
            return jnp.bool_(True)
        return self.margin(s, box, pl.ref_s, pl.ref_box, self.skin) > 0

    def outer_valid(self, s, box, pl: PairList):
        """True while the inner list can still be pruned from the outer one."""
        if self.method == "dense":
            return jnp.bool_(True)
        return self.margin(s, box, pl.outer_s, pl.outer_box, self.outer_skin) >= self.skin

    def rebuild_outer(self, s, box, pl: PairList) -> PairList:
        """Rebuild one replica's jax-md list (dr_threshold = 0: jax-md always rebuilds)."""
        if self.method == "dense":
            return pl
        s = jnp.mod(s, 1.0)
        nbrs = pl.nbrs.update(s, box=box)
        err = jnp.where((nbrs.error.code & _JAXMD_ERROR_BITS) != 0, ERROR_JAXMD, 0)
        return pl._replace(outer_s=s, outer_box=box, nbrs=nbrs,
                           error=(pl.error | err).astype(jnp.int32),
                           builds=pl.builds.at[1].add(1))

    def prune(self, s, box, radii, pl: PairList) -> PairList:
        """Re-prune one replica's inner list from its outer list at the current positions."""
        if self.method == "dense":
            return pl
        s = jnp.mod(s, 1.0)
        capacity = pl.idx.shape[-1]
        if _pairkernel.resolve("auto", s.dtype) == "numba":
            # one pass on the CPU (~10x faster than the gathers, cumsum and scatter below at
            # N = 32 000, where a prune every ~8 steps made a third of the step's time)
            idx, count = _pairkernel.prune_pairs(s, box, radii, pl.nbrs.idx, self.skin, capacity)
        else:
            g = pair_geometry(s, box, radii, pl.nbrs.idx)
            keep = g.valid & (g.delta > -self.skin)
            slot = jnp.where(keep, jnp.cumsum(keep) - 1, capacity)
            idx = jnp.full((2, capacity), self.n, jnp.int32).at[:, slot].set(
                pl.nbrs.idx.astype(jnp.int32), mode="drop")
            count = jnp.sum(keep).astype(jnp.int32)
        err = pl.error | jnp.where(count > capacity, ERROR_CAPACITY, 0)
        return pl._replace(idx=idx, ref_s=s, ref_box=box, error=err.astype(jnp.int32),
                           builds=pl.builds.at[0].add(1), count=count)


@functools.lru_cache(maxsize=64)
def _neighbor_fn(search: PairSearch):
    """One jax-md neighbour-list factory per search (the box is always passed at build time)."""
    from ._jaxmd import partition, space   # only for host_outer=False: ~0.1 s of import

    box = jnp.ones(search.dim)
    displacement, _ = space.periodic_general(box, fractional_coordinates=True)
    return partition.neighbor_list(
        displacement, box, r_cutoff=search.jaxmd_cutoff,
        dr_threshold=0.0, capacity_multiplier=1.25,
        format=partition.NeighborListFormat.OrderedSparse, fractional_coordinates=True)


_CELL_LIST_FNS: dict = {}


def _canonical(search: PairSearch, nbrs, slack: float):
    """Give equal static fields to equivalent jax-md lists, so jit reuses compiled code.

    jax-md stores the fractional cell size (a jax Array, which breaks re-allocation: SPEC §5)
    and a fresh cell-list closure in static fields at every allocation; both matter only through
    the number k of cells per side, so we store 1/k and one closure per k. Capacities are
    rounded up to a few sizes (times ``slack``).
    """
    occupancy = _bucket(nbrs.max_occupancy * slack)
    # pad the template's list to the new capacity, so that built lists have the same shape
    idx = jnp.pad(nbrs.idx, ((0, 0), (0, occupancy - nbrs.idx.shape[1])), constant_values=search.n)
    nbrs = nbrs.set(idx=idx)
    if nbrs.cell_list_fn is None:
        return nbrs.set(cell_size=None, max_occupancy=occupancy)
    k = int(np.floor(1.0 / float(nbrs.cell_size) + 1e-9))
    cl_fn = _CELL_LIST_FNS.setdefault((search, k), nbrs.cell_list_fn)
    return nbrs.set(cell_size=1.0 / k, cell_list_fn=cl_fn, max_occupancy=occupancy,
                    cell_list_capacity=_bucket(nbrs.cell_list_capacity * slack, base=4))


def _outer_batched(search, s, box, pl):
    """Rebuild the outer lists of a batch; compiled once per jax-md list (whatever the inner
    list's capacity)."""
    inner = pl.idx, pl.ref_s, pl.ref_box
    pl = _outer_jit(search, s, box, pl._replace(idx=None, ref_s=None, ref_box=None))
    return pl._replace(idx=inner[0], ref_s=inner[1], ref_box=inner[2])


def _outer_host(search, s, box, pl, pairs=None):
    """The outer lists of a batch built on the host (``_host_pairs``): every pair closer than
    contact_max + outer_skin (the range the margin argument needs), i < j, padded with N. More
    pairs than the list holds sets ERROR_JAXMD (reallocate). ``pairs``: ``_host_pairs`` of
    (s, box), when the caller has them already."""
    B, capacity = s.shape[0], pl.nbrs.idx.shape[-1]
    idx = np.full((B, 2, capacity), search.n, np.int32)
    over = np.zeros(B, np.int32)
    for b, p in enumerate(_host_pairs(search, s, box) if pairs is None else pairs):
        if len(p) > capacity:
            over[b] = ERROR_JAXMD
            continue
        idx[b, :, :len(p)] = p.T
    return _install_outer(s, box, pl, idx, over)


@jax.jit
def _install_outer(s, box, pl, idx, over):
    """The host-built outer pairs ``idx`` (B, 2, P) into the lists of a batch (one dispatch)."""
    idx = idx.astype(pl.nbrs.idx.dtype)
    nbrs = pl.nbrs._replace(idx=idx) if isinstance(pl.nbrs, HostPairs) else pl.nbrs.set(idx=idx)
    return pl._replace(outer_s=jnp.mod(s, 1.0).astype(pl.outer_s.dtype),
                       outer_box=box.astype(pl.outer_box.dtype), nbrs=nbrs,
                       error=(pl.error | over).astype(jnp.int32),
                       builds=pl.builds.at[:, 1].add(1))


def _host_pairs(search, s, box) -> list[np.ndarray]:
    """Per replica, the (P, 2) pairs i < j closer than contact_max + outer_skin, sorted by
    (i, j): deterministic, and i-ordered (``periodic_pairs``)."""
    s_np = np.mod(np.asarray(s, np.float64), 1.0)
    box_np = np.asarray(box, np.float64)
    cutoff = search.contact_max + search.outer_skin
    return [periodic_pairs(s_np[b] * box_np[b], box_np[b], cutoff) for b in range(s_np.shape[0])]


def periodic_pairs(x, box, cutoff) -> np.ndarray:
    """The (P, 2) pairs i < j of positions ``x`` (N, d) in the periodic box ``box`` (d,) closer
    than ``cutoff`` (distance ≤ cutoff), sorted by (i, j). A numba cell list where numba is
    there and the box holds 3 cells a side, else a periodic k-d tree (the same pairs)."""
    x = np.mod(np.asarray(x, np.float64), box)
    x = np.where(x >= box, 0.0, x)       # mod can round up to the box side
    n = x.shape[0]
    ncell = np.floor(box / cutoff).astype(np.int64)
    if _pairkernel._numba() is not None and np.all(ncell >= 3):
        # measured (exploratory, on random positions at φ = 0.66, stop 14): 2.9-3.4x faster
        # than the k-d tree at N = 500 ... 32 000
        from ._celllist import cell_pairs

        cap = max(64, 40 * n)
        pairs, count = cell_pairs(x, box, cutoff, ncell, cap)
        if count > cap:
            pairs, count = cell_pairs(x, box, cutoff, ncell, count)
        return pairs[:count]
    from scipy.spatial import cKDTree

    # leaves of 8, unbalanced: ~1.5x faster to build and query at N = 2000 than the defaults
    tree = cKDTree(x, leafsize=8, balanced_tree=False, compact_nodes=False, boxsize=box)
    pairs = tree.query_pairs(cutoff, output_type="ndarray")
    if pairs.size == 0:
        return np.zeros((0, 2), np.int32)
    key = pairs[:, 0].astype(np.int64) * n + pairs[:, 1]
    return pairs[np.argsort(key)]       # one key: ~7x faster than a lexsort


@functools.partial(jax.jit, static_argnums=(0,))
def _outer_jit(search, s, box, pl):
    return jax.vmap(search.rebuild_outer)(s, box, pl)


@functools.partial(jax.jit, static_argnums=(0, 5))
def _prune_batched(search, s, box, radii, pl, in_r):
    return jax.vmap(search.prune, in_axes=(0, 0, in_r, 0))(s, box, radii, pl)


@functools.partial(jax.jit, static_argnums=(5,))
def _count_in_range(s, box, radii, idx, skin, in_r):
    def one(s, box, radii, idx):
        g = pair_geometry(s, box, radii, idx)
        return jnp.sum(g.valid & (g.delta > -skin))
    return jax.vmap(one, in_axes=(0, 0, in_r, 0))(s, box, radii, idx)


def _bucket(x: float, base: int = 64) -> int:
    """Round a capacity up to base · 1.25^k so reallocations rarely change shapes."""
    k = math.ceil(math.log(max(x, base) / base) / math.log(1.25) - 1e-9)
    return int(math.ceil(base * 1.25**k))
