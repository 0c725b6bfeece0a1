"""The JAX backend's pair lists, built on the device: jax-md's outer list, a JAX-pruned inner one.

The outer list is jax-md's ``partition.neighbor_list`` (OrderedSparse half list, fractional
coordinates in ``space.periodic_general``, the box passed at every build); the inner list keeps
its pairs closer than R_i + R_j + skin, compacted into a fixed capacity (``lists``). Both are
rebuilt inside the compiled minimisation loop when ``lists.list_margin`` says so, with no host
round trip; only an overflow (a capacity is a static shape) returns to the host to reallocate.

jax-md 0.2.29, as used here (SPEC §5): its error code is a uint8 bit mask, of which only bits
1 | 2 | 4 are read (bit 8, "malformed box", is set for valid boxes with fractional coordinates);
its ``update`` rebuilds on displacement only, so the rebuild is decided here (a shrinking box
moves pairs into range without moving droplets); the static field ``cell_size`` holds a jax
Array after ``allocate``, which breaks re-allocation, and is replaced by a float (and the cell
list function shared per grid) so that equivalent lists compile once; ``neighbor_list`` casts
its default box to float32 and stops its gradient, so the box is always passed explicitly.
"""

from __future__ import annotations

import functools
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..physics import box as boxes
from ..physics.pairs import pair_geometry
from .lists import ERROR_INNER, ERROR_OUTER, ListSpec, bucket, list_margin

__all__ = ["DeviceLists", "allocate", "is_complete", "outer_valid", "rebuild_outer", "prune"]

_JAXMD_ERROR_BITS = 1 | 2 | 4  # neighbour overflow | cell-list overflow | cell size too small


class DeviceLists(NamedTuple):
    """One replica's pair lists (a pytree; batched along axis 0)."""

    inner: jax.Array        # (2, M) pairs i < j; N marks an empty slot
    ref_s: jax.Array        # (N, d) positions at the last inner build
    ref_box: jax.Array      # (d,), or (d, d) a box matrix
    outer_s: jax.Array      # (N, d) positions at the last outer build
    outer_box: jax.Array
    error: jax.Array        # () int32: 0, or ERROR_* bits (reallocate)
    count: jax.Array        # () int32 pairs kept at the last inner build
    nbrs: Any               # the jax-md NeighborList, or None for "dense"


def _margin(spec: ListSpec, s, box, ref_s, ref_box, skin):
    ds = s - ref_s
    if jnp.ndim(box) == 2:     # a box matrix: its smallest stretch since the build bounds ρ
        ds = (ds - jnp.round(ds)) @ box.T
        m = jnp.sqrt(jnp.max(jnp.sum(ds * ds, axis=-1)))
        return list_margin(m, boxes.smallest_stretch(box, ref_box, jnp), skin, spec.contact_max)
    ds = (ds - jnp.round(ds)) * box
    m = jnp.sqrt(jnp.max(jnp.sum(ds * ds, axis=-1)))
    return list_margin(m, jnp.min(box / ref_box), skin, spec.contact_max)


def is_complete(spec: ListSpec, s, box, pl: DeviceLists):
    """True while no pair outside the inner list can have come into contact."""
    if spec.method == "dense":
        return jnp.bool_(True)
    return _margin(spec, s, box, pl.ref_s, pl.ref_box, spec.skin) > 0


def outer_valid(spec: ListSpec, s, box, pl: DeviceLists):
    """True while the inner list can still be pruned from the outer one."""
    if spec.method == "dense":
        return jnp.bool_(True)
    return _margin(spec, s, box, pl.outer_s, pl.outer_box, spec.outer_skin) >= spec.skin


def rebuild_outer(spec: ListSpec, s, box, pl: DeviceLists) -> DeviceLists:
    """jax-md's rebuild of one replica's outer list (``dr_threshold = 0``: it always rebuilds)."""
    if spec.method == "dense":
        return pl
    s = jnp.mod(s, 1.0)
    nbrs = pl.nbrs.update(s, box=box)
    err = jnp.where((nbrs.error.code & _JAXMD_ERROR_BITS) != 0, ERROR_OUTER, 0)
    return pl._replace(outer_s=s, outer_box=box, nbrs=nbrs,
                       error=(pl.error | err).astype(jnp.int32))


def _kept(spec: ListSpec, s, box, radii, outer):
    """Which pairs of ``outer`` the inner list keeps: closer than R_i + R_j + skin."""
    g = pair_geometry(s, box, radii, outer)
    return g.valid & (g.delta > -spec.skin)


def prune(spec: ListSpec, s, box, radii, pl: DeviceLists) -> DeviceLists:
    """Re-prune one replica's inner list from its outer list at the current positions."""
    if spec.method == "dense":
        return pl
    s = jnp.mod(s, 1.0)
    capacity = pl.inner.shape[-1]
    outer = pl.nbrs.idx
    keep = _kept(spec, s, box, radii, outer)
    slot = jnp.where(keep, jnp.cumsum(keep) - 1, capacity)
    inner = jnp.full((2, capacity), spec.n, jnp.int32).at[:, slot].set(outer.astype(jnp.int32),
                                                                      mode="drop")
    count = jnp.sum(keep).astype(jnp.int32)
    err = pl.error | jnp.where(count > capacity, ERROR_INNER, 0)
    return pl._replace(inner=inner, ref_s=s, ref_box=box, error=err.astype(jnp.int32),
                       count=count)


# --------------------------------------------------------------------------- allocation


@functools.lru_cache(maxsize=64)
def _neighbor_fn(spec: ListSpec):
    """One jax-md neighbour-list factory per spec; the cutoff is inflated by 1/headroom so
    that its cells stay large enough while the box shrinks (pruning restores the exact range)."""
    from jax_md import partition, space

    unit_box = jnp.ones(spec.dim)
    displacement, _ = space.periodic_general(unit_box, fractional_coordinates=True)
    return partition.neighbor_list(
        displacement, unit_box, r_cutoff=spec.outer_cutoff / spec.headroom, dr_threshold=0.0,
        capacity_multiplier=1.25, format=partition.NeighborListFormat.OrderedSparse,
        fractional_coordinates=True)


_CELL_LIST_FNS: dict = {}


def _canonical(spec: ListSpec, nbrs, slack: float):
    """Equal static fields for equivalent jax-md lists, so that jit reuses compiled code: the
    fractional cell size as the float 1/k (k cells a side) and one cell-list function per k;
    capacities rounded up to a few sizes (times ``slack``)."""
    occupancy = bucket(nbrs.max_occupancy * slack)
    idx = jnp.pad(nbrs.idx, ((0, 0), (0, occupancy - nbrs.idx.shape[1])), constant_values=spec.n)
    nbrs = nbrs.set(idx=idx)
    if nbrs.cell_list_fn is None:
        return nbrs.set(cell_size=None, max_occupancy=occupancy)
    k = int(np.floor(1.0 / float(nbrs.cell_size) + 1e-9))
    cl_fn = _CELL_LIST_FNS.setdefault((spec, k), nbrs.cell_list_fn)
    return nbrs.set(cell_size=1.0 / k, cell_list_fn=cl_fn, max_occupancy=occupancy,
                    cell_list_capacity=bucket(nbrs.cell_list_capacity * slack, base=4))


@functools.partial(jax.jit, static_argnums=(0,))
def _outer_all(spec, s, box, pl):
    return jax.vmap(functools.partial(rebuild_outer, spec))(s, box, pl)


@functools.partial(jax.jit, static_argnums=(0, 5))
def _prune_all(spec, s, box, radii, pl, radii_axis):
    return jax.vmap(functools.partial(prune, spec), in_axes=(0, 0, radii_axis, 0))(s, box, radii, pl)


@functools.partial(jax.jit, static_argnums=(0, 5))
def _count_all(spec, s, box, radii, outer, radii_axis):
    def one(s, box, radii, outer):
        return jnp.sum(_kept(spec, s, box, radii, outer))
    return jax.vmap(one, in_axes=(0, 0, radii_axis, 0))(s, box, radii, outer)


def allocate(spec: ListSpec, s, box, radii, *, shrink: float = 1.0, slack: float = 1.0,
             inner_slack: float | None = None, capacity: int | None = None) -> DeviceLists:
    """Fresh batched lists for fractional positions ``s`` (B, N, d), boxes ``box`` (B, d) and
    radii ((), (N,) or (B, N), device arrays of the working dtype).

    Not jittable (it sets the static capacities). The lists are sized as if the box were
    already ``shrink`` times its size (a packing still being compressed), with ``slack`` times
    the usual spare capacity (``inner_slack`` for the inner list, default ``slack``: its
    unused slots cost every force evaluation, the outer list's only its rebuilds);
    ``capacity`` forces the inner list's."""
    B, n, dim = s.shape
    s = jnp.mod(s, 1.0)
    radii_axis = 0 if jnp.ndim(radii) > 1 else None
    zeros = jnp.zeros(B, jnp.int32)
    if spec.method == "dense":
        i, j = np.triu_indices(n, 1)
        inner = jnp.broadcast_to(jnp.asarray(np.stack([i, j]), jnp.int32), (B, 2, i.size))
        return DeviceLists(inner, s, box, s, box, zeros, zeros + i.size, None)
    sized = box * shrink
    # the template is the replica with the smallest box: it has the coarsest fractional cells
    if jnp.ndim(box) == 3:      # box matrices: their perpendicular widths
        t = int(np.argmin([np.min(boxes.perpendicular_widths(b)) for b in np.asarray(sized)]))
    else:
        t = int(np.argmin(np.min(np.asarray(sized), axis=1)))
    extra = 0
    while True:
        with warnings.catch_warnings():
            # jax-md 0.2.29's allocate scatters int64 into int32 (a FutureWarning in jax 0.10)
            warnings.filterwarnings("ignore", "scatter inputs have incompatible types",
                                    FutureWarning)
            nbrs0 = _neighbor_fn(spec).allocate(s[t], box=sized[t], extra_capacity=extra)
        nbrs0 = _canonical(spec, nbrs0, slack)
        nbrs = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + x.shape), nbrs0)
        pl = DeviceLists(jnp.zeros((B, 2, 1), jnp.int32), s, box, s, box, zeros, zeros, nbrs)
        pl = _outer_all(spec, s, sized, pl)
        if not bool(jnp.any(pl.error)):
            break
        extra = max(2 * extra, 2)
    if capacity is None:
        counts = _count_all(spec, s, sized, radii, pl.nbrs.idx, radii_axis)
        inner = slack if inner_slack is None else inner_slack
        capacity = bucket(spec.capacity_factor * inner * int(jnp.max(counts)) + 16)
    pl = pl._replace(inner=jnp.zeros((B, 2, capacity), jnp.int32))
    pl = _prune_all(spec, s, box, radii, _outer_all(spec, s, box, pl), radii_axis)
    if bool(jnp.any(pl.error)):
        return allocate(spec, s, box, radii, shrink=shrink, slack=slack,
                        inner_slack=inner_slack, capacity=bucket(1.5 * capacity))
    return pl
