"""Minimise the enthalpy H = U + Π V over droplet positions and box (or U at fixed volume).

Degrees of freedom of one replica, mass-weighted so FIRE sees unit masses:

    pos = s · L_ref                 (N, d)  fractional positions scaled to a length
    box = M · ln(L / L_ref)         (0,), (1,) isotropic or (d,) orthorhombic,  M = √(c V_ref)

with L_ref the box at the start of the stage. Their generalised forces are
−∂H/∂pos = F_i L/L_ref (≈ the real force on droplet i) and −∂H/∂box = (W − d Π V)/M (isotropic)
or (W_aa − Π V)/M (orthorhombic), W the virial; they vanish exactly at force balance and P = Π.

Convergence (SPEC §1): max_i |F_i| / ⟨f⟩ < tol and |P/Π − 1| < tol, with ⟨f⟩ the mean contact
force (benchmarks against other codes may ask instead for an absolute max_i |F_i| and a
separate pressure tolerance). At fixed volume only the first applies; a state whose mean contact force falls below
``UNJAMMED_FORCE`` (σ⟨R⟩) is reported as converged and unjammed.

``run_chunk`` runs many replicas together (``vmap`` inside ``lax.while_loop``), each stopping on its
own criteria. Pair-list rebuilds are decided once for the whole batch, outside the ``vmap`` (a
``lax.cond`` under ``vmap`` would become a select and rebuild every step, SPEC §5).
"""

from __future__ import annotations

import dataclasses
import functools
import os
from enum import IntEnum
from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import _pairkernel
from ._energy import ColumnTerms, column_forces, forces_and_virial
from ._fire import FireConfig, FireState, damped_step, fire_init, fire_step
from ._neighbors import NEEDS_OUTER, PairList, PairSearch

__all__ = ["Status", "Params", "Replica", "Problem", "UNJAMMED_FORCE"]

UNJAMMED_FORCE = 1e-12


class Status(IntEnum):
    RUNNING = 0
    CONVERGED = 1
    DIVERGED = 2
    STEP_CAP = 3
    STALLED = 4     # set by the driver: no progress at the precision's resolution floor


class Params(NamedTuple):
    """Traced per-replica parameters (changing them does not recompile)."""

    pressure: jax.Array   # () reduced target pressure p̂ (ignored at fixed volume)
    alpha: jax.Array      # () force-law exponent
    tol: jax.Array        # () convergence tolerance (relative force residual)
    dt_max: jax.Array     # () FIRE's largest time step
    max_steps: jax.Array  # () int32 step cap of this stage
    radii: jax.Array      # () equal droplets, or (N,) radii (reduced)
    force_tol: jax.Array  # () alternatively, converged when max|F| < this (absolute; 0: unused)
    pressure_tol: jax.Array  # () |P/Π − 1| tolerance


class Aux(NamedTuple):
    pressure: jax.Array
    mean_force: jax.Array
    max_force: jax.Array
    energy: jax.Array
    n_contacts: jax.Array


class Replica(NamedTuple):
    fire: FireState
    box_ref: jax.Array    # (d,) L_ref
    status: jax.Array     # () int32 Status


@dataclasses.dataclass(frozen=True)
class Problem:
    """Static structure of a minimisation (changing it recompiles)."""

    n: int
    dim: int
    box_dof: str                 # "none" (fixed volume), "isotropic", "orthorhombic"
    search: PairSearch
    box_mass: float = 0.35       # c in M = √(c V_ref) (see _mass)
    fire: FireConfig = FireConfig()
    integrator: str = "fire"     # or "damped_md": Newtonian dynamics with Stokes drag
    drag: float = 0.0            # damped_md: reduced drag of a droplet of radius ⟨R⟩ (mass 1)
    column: ColumnTerms | None = None   # body force and walls along z (a column scene only)
    batching: str = "auto"       # how a batch steps: "vmap", "map" (one replica after another
    #                              in the compiled loop), "auto": map on CPU, vmap elsewhere
    pair_kernel: str = "auto"    # "auto": the numba custom call for float64 on CPU, else JAX's
    #                              (``_pairkernel``); "jax" or "numba" to force one
    fuse_loop: bool = True       # with the numba kernel, FIRE's whole inner loop (steps until
    #                              the list must be re-pruned) is one custom call
    #                              (``_pairkernel.fire_inner``); JAMJAX_FUSE_LOOP=0 turns it off

    def batch_mode(self) -> str:
        """"vmap" or "map". On CPU a vmapped batch is slower per replica than one replica alone
        (XLA:CPU's batched gathers and scatters; benchmarks/step_profile.py), and it steps
        every replica until the slowest has converged; ``map`` runs each running replica's step
        unbatched, in turn, and skips the stopped ones. Accelerators keep ``vmap``."""
        mode = self.batching if self.batching != "auto" else os.environ.get("JAMJAX_BATCHING", "auto")
        if mode not in ("auto", "vmap", "map"):
            raise ValueError(f"batching = {mode!r}: use 'auto', 'vmap' or 'map' "
                             "(JAMJAX_BATCHING sets it for every problem)")
        if mode != "auto":
            return mode
        return "map" if jax.default_backend() == "cpu" else "vmap"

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

    def fused(self, dtype, mode: str) -> bool:
        """Whether the runner steps with the fused numba FIRE loop: FIRE (not damped dynamics),
        no column terms, the numba pair kernel, one replica or a ``map`` batch."""
        if os.environ.get("JAMJAX_FUSE_LOOP", "1") == "0" or not self.fuse_loop:
            return False
        return (self.integrator == "fire" and self.column is None and mode == "map"
                and _pairkernel.resolve(self.pair_kernel, dtype) == "numba")

    def fire_inner(self, rep: Replica, params: Params, pl: PairList, unit, budget):
        """Up to ``budget`` FIRE steps of one replica in one custom call, exactly the XLA inner
        loop's (``_runner``): stops when the replica stops or its inner list is incomplete.
        Returns (replica, steps taken, list complete)."""
        f, cfg, search = rep.fire, self.fire, self.search
        dtype = f.x["pos"].dtype
        if self.n_box:
            xvf = jnp.stack([f.x["box"], f.v["box"], f.force["box"]])
        else:
            xvf = jnp.zeros((3, 1), dtype)
        fs = jnp.concatenate([jnp.stack([f.dt, f.a]).astype(dtype),
                              jnp.stack([jnp.asarray(a, dtype) for a in f.aux])])
        st = jnp.stack([f.n_pos, f.step, rep.status]).astype(jnp.int32)
        prm = jnp.stack([jnp.asarray(a, dtype) for a in (
            params.pressure, params.alpha, params.tol, params.dt_max, params.force_tol,
            params.pressure_tol, search.skin, search.contact_max, self.box_mass, cfg.max_step,
            cfg.max_box_step, cfg.f_inc, cfg.f_dec, cfg.a_start, cfg.f_a, cfg.dt_min_fraction,
            UNJAMMED_FORCE)])
        iprm = jnp.stack([jnp.asarray(a, jnp.int32) for a in (
            params.max_steps, budget, unit, search.method == "dense", cfg.n_delay)])
        x, v, force, xvf, fs, st = _pairkernel.fire_inner(
            self.n_box, f.x["pos"], f.v["pos"], f.force["pos"], xvf, fs, st, rep.box_ref,
            pl.ref_s, pl.ref_box, params.radii, prm, iprm, pl.idx)
        nb = self.n_box
        aux = Aux(*(fs[2 + k].astype(jnp.asarray(a).dtype) for k, a in enumerate(f.aux)))
        fire = f._replace(x={"pos": x, "box": xvf[0, :nb]}, v={"pos": v, "box": xvf[1, :nb]},
                          force={"pos": force, "box": xvf[2, :nb]}, aux=aux,
                          dt=fs[0].astype(f.dt.dtype), a=fs[1].astype(f.a.dtype),
                          n_pos=st[0].astype(f.n_pos.dtype), step=st[1].astype(f.step.dtype))
        return rep._replace(fire=fire, status=st[2].astype(rep.status.dtype)), st[3], st[4] != 0

    @property
    def n_box(self) -> int:
        return {"none": 0, "isotropic": 1, "orthorhombic": self.dim}[self.box_dof]

    # ------------------------------------------------------------------ one replica
    def _mass(self, box_ref):
        """M of the box coordinate M ln(L/L_ref). The box mode's stiffness is d² V B / M² (B
        the bulk modulus, O(1) in σ/⟨R⟩ even at jamming), the droplets' ~π z: M² = c V keeps
        the two comparable at every N. (M² ∝ N L², which grows like L⁵, made the box too stiff
        for FIRE at N = 64 or too slow at N = 2000.)"""
        return jnp.sqrt(self.box_mass * jnp.prod(box_ref))

    def coordinates(self, x, box_ref):
        """(s, box) from FIRE coordinates."""
        s = x["pos"] / box_ref
        if self.n_box == 0:
            return s, box_ref
        return s, box_ref * jnp.exp(x["box"] / self._mass(box_ref))

    def initial_x(self, s, box):
        return {"pos": s * box, "box": jnp.zeros(self.n_box, s.dtype)}

    def force_fn(self, params: Params, box_ref, idx, unit_alpha=None):
        """Generalised forces and Aux at FIRE coordinates x. ``unit_alpha``: a traced bool, not
        batched, true when α = 1 for the whole batch (the runner's fast path, ``_energy._power``)."""
        def force(x):
            s, box = self.coordinates(x, box_ref)
            kernel = (_pairkernel.forces_and_virial
                      if _pairkernel.resolve(self.pair_kernel, s.dtype) == "numba"
                      else forces_and_virial)
            res = kernel(s, box, params.radii, params.alpha, idx, unit_alpha)
            if self.column is not None:
                f_ext, u_ext, f_wall, n_wall = column_forces(s, box, params.radii, params.alpha,
                                                             self.column, unit_alpha)
                res = res._replace(force=res.force + f_ext, energy=res.energy + u_ext,
                                   force_sum=res.force_sum + f_wall,
                                   n_contacts=res.n_contacts + n_wall)
            volume = jnp.prod(box)
            pressure = jnp.sum(res.virial) / (self.dim * volume)
            if self.box_dof == "isotropic":
                f_box = (jnp.sum(res.virial, keepdims=True) - self.dim * params.pressure * volume)
            elif self.box_dof == "orthorhombic":
                f_box = res.virial - params.pressure * volume
            else:
                f_box = jnp.zeros(0, s.dtype)
            mean_f = res.force_sum / jnp.maximum(res.n_contacts, 1.0)
            max_f = jnp.sqrt(jnp.max(jnp.sum(res.force**2, axis=-1)))
            gen = {"pos": res.force * (box / box_ref), "box": f_box / self._mass(box_ref)}
            return gen, Aux(pressure, mean_f, max_f, res.energy, res.n_contacts)
        return force

    def step_limit(self, box_ref):
        """Per-element step factors: each droplet moves at most ``max_step`` (reduced length),
        the box's ln L at most ``max_box_step``."""
        cfg = self.fire

        def limit(dx):
            d_pos = jnp.sqrt(jnp.sum(dx["pos"] ** 2, axis=-1, keepdims=True))
            pos = jnp.minimum(1.0, cfg.max_step / jnp.maximum(d_pos, 1e-300))
            out = {"pos": pos, "box": jnp.ones_like(dx["box"])}
            if self.n_box:
                d_box = jnp.abs(dx["box"]) / self._mass(box_ref)
                out["box"] = jnp.minimum(1.0, cfg.max_box_step / jnp.maximum(d_box, 1e-300))
            return out
        return limit

    def residuals(self, aux: Aux, params: Params):
        """(force residual max|F|/⟨f⟩, pressure residual |P/Π − 1|) of a state."""
        res_f = jnp.where(aux.n_contacts > 0, aux.max_force / jnp.maximum(aux.mean_force, 1e-300),
                          jnp.where(aux.max_force > 0, jnp.inf, 0.0))
        if self.n_box:
            res_p = jnp.abs(aux.pressure / params.pressure - 1.0)
        else:
            res_p = jnp.zeros_like(res_f)
        return res_f, res_p

    def status_of(self, rep: Replica, params: Params):
        aux = rep.fire.aux
        res_f, res_p = self.residuals(aux, params)
        finite = jnp.isfinite(aux.energy) & jnp.isfinite(aux.max_force) & jnp.isfinite(aux.pressure)
        converged = (((res_f < params.tol) | (aux.max_force < params.force_tol))
                     & (res_p < params.pressure_tol))
        if not self.n_box:
            converged = converged | (aux.mean_force < UNJAMMED_FORCE)
        status = jnp.where(~finite, Status.DIVERGED,
                           jnp.where(converged, Status.CONVERGED,
                                     jnp.where(rep.fire.step >= params.max_steps, Status.STEP_CAP,
                                               Status.RUNNING)))
        return jnp.where(rep.status == Status.RUNNING, status, rep.status).astype(jnp.int32)

    def init_replica(self, s, box, params: Params) -> Replica:
        """A replica at rest at (s, box); its forces are computed when a run starts."""
        x = self.initial_x(s, box)
        dtype = s.dtype
        aux = Aux(*(jnp.zeros((), dtype) for _ in Aux._fields))
        fire = fire_init(x, jax.tree_util.tree_map(jnp.zeros_like, x), aux, params.dt_max, self.fire)
        return Replica(fire, box, jnp.asarray(Status.RUNNING, jnp.int32))

    def state_of(self, rep: Replica):
        return self.coordinates(rep.fire.x, rep.box_ref)

    # ------------------------------------------------------------------ a batch
    def make_runner(self):
        """``run(reps, pl, params, n_steps) -> (reps, pl)``, jitted; all arguments batched.

        Runs up to ``n_steps`` steps; returns early when every replica has stopped or when the
        lists need the caller's attention (``pl.error``: an outer rebuild, NEEDS_OUTER, or a
        reallocation). Forces are recomputed on entry, so a run may
        follow an allocation or a change of parameters.
        """
        return self._runner(self.batch_mode())

    @functools.lru_cache(maxsize=32)  # one compiled runner per static structure and batching
    def _runner(self, mode: str):
        search = self.search

        def step_one(rep: Replica, params: Params, idx, unit, masked=True):
            if self.integrator == "damped_md":
                # mass ∝ R³ and Stokes drag ∝ R per droplet (reduced: ⟨R⟩ has mass 1); the
                # box coordinate is a piston of unit mass and the same drag
                r = params.radii[..., None] if jnp.ndim(params.radii) else params.radii
                mass = {"pos": r**3, "box": jnp.ones((), rep.box_ref.dtype)}
                drag = {"pos": self.drag * r, "box": jnp.asarray(self.drag, rep.box_ref.dtype)}
                new = damped_step(rep.fire, self.force_fn(params, rep.box_ref, idx, unit), params.dt_max,
                                  self.step_limit(rep.box_ref), mass, drag)
            else:
                new = fire_step(rep.fire, self.force_fn(params, rep.box_ref, idx, unit), params.dt_max,
                                self.step_limit(rep.box_ref), self.fire)
            if not masked:   # one replica: the loop only steps it while it is running
                return rep._replace(fire=new)
            running = rep.status == Status.RUNNING
            return rep._replace(fire=jax.tree_util.tree_map(
                lambda a, b: jnp.where(running, a, b), new, rep.fire))

        def refresh_one(rep: Replica, params: Params, idx, unit):
            F, aux = self.force_fn(params, rep.box_ref, idx, unit)(rep.fire.x)
            return rep._replace(fire=rep.fire._replace(force=F, aux=aux))

        def running_any(reps):
            return jnp.any(reps.status == Status.RUNNING)

        def run(reps, pl: PairList, params: Params, n_steps):
            ra = 0 if params.radii.ndim > 1 else None
            p_axes = Params(0, 0, 0, 0, 0, ra, 0, 0)
            if reps.status.shape[0] == 1:
                # One replica (jam, relax): the same loop without the batch axis. vmap over a
                # batch of one and the per-step masking cost ~40 % of the step on CPU
                # (benchmarks/step_profile.py).
                one = jax.tree_util.tree_map(lambda a: a[0], (reps, pl))
                p_one = Params(*(a if ax is None else a[0] for a, ax in zip(params, p_axes)))
                out = loop(*one, p_one, n_steps, Params(*(None,) * len(Params._fields)), False)
                return jax.tree_util.tree_map(lambda a: a[None], out)
            return loop(reps, pl, params, n_steps, p_axes, True)

        def loop(reps, pl: PairList, params: Params, n_steps, p_axes, batched):
            ra = p_axes.radii
            # Princen's α = 1 for every replica: decided once per call, outside the vmap, so
            # the force kernel skips the power at run time (``_energy._power``).
            unit = jnp.all(params.alpha == 1.0)

            def vm(f, in_axes=0):
                return jax.vmap(f, in_axes=in_axes) if batched else f

            vmap_p = lambda f: vm(lambda r, p, i: f(r, p, i, unit), (0, p_axes, 0))  # noqa: E731
            sequential = batched and mode == "map"

            def step_all(reps, params, idx):
                """One step of every running replica: vmapped, or (``map``) one replica after
                another inside the compiled loop, a stopped one skipped (``lax.cond``)."""
                if not sequential:
                    return vm(lambda r, p, i: step_one(r, p, i, unit, batched), (0, p_axes, 0))(
                        reps, params, idx)
                # lax.map (a scan): each replica is sliced out, stepped and stacked into the
                # output, O(B) traffic (a fori_loop updating the carried batch in place showed
                # no consistent gain: docs/performance.md §6).
                p_b = Params(*(None if ax is None else a for a, ax in zip(params, p_axes)))

                def one(xs):
                    r, i, pb = xs
                    p = Params(*(a if ax is None else b for a, b, ax in zip(params, pb, p_axes)))
                    return jax.lax.cond(r.status == Status.RUNNING,
                                        lambda r: step_one(r, p, i, unit, False), lambda r: r, r)
                return jax.lax.map(one, (reps, idx, p_b))

            def with_status(reps, ok=True):
                status = vm(self.status_of, (0, p_axes))(reps, params)
                return reps._replace(status=jnp.where(ok, status, reps.status))

            def refresh(reps, pl):
                reps = vmap_p(refresh_one)(reps, params, pl.idx)
                return with_status(reps, ~jnp.any(pl.error != 0))

            def rebuild(reps, pl):
                # The inner list is re-pruned here; a jax-md (outer) rebuild is left to the
                # caller (NEEDS_OUTER): it is rare, and keeping jax-md's list construction out
                # of this loop halves its compile time.
                s, box = vm(self.state_of)(reps)
                outer_ok = jnp.all(vm(search.outer_valid)(s, box, pl))

                def prune(reps, pl):
                    pl = vm(search.prune, (0, 0, ra, 0))(s, box, params.radii, pl)
                    return refresh(reps, pl), pl

                def defer(reps, pl):
                    return reps, pl._replace(error=pl.error | NEEDS_OUTER)

                return jax.lax.cond(outer_ok, prune, defer, reps, pl)

            def inner_cond(c):
                reps, pl, k, complete = c
                return (k < n_steps) & complete & running_any(reps)

            def inner_loop(m):
                """Steps until the list is incomplete, over its first ``m`` slots."""
                def body(c):
                    reps, pl, k, _ = c
                    reps = step_all(reps, params, pl.idx[..., :m])
                    s, box = vm(self.state_of)(reps)
                    complete = jnp.all(vm(search.is_complete)(s, box, pl))
                    # The new forces are exact only if the list is still complete; if not,
                    # the status is decided after the rebuild.
                    return with_status(reps, complete), pl, k + 1, complete

                return lambda reps, pl, k: jax.lax.while_loop(
                    inner_cond, body, (reps, pl, k, jnp.bool_(True)))

            # The list's pairs fill its first ``count`` slots: step over the shortest prefix
            # that holds them (PairSearch.slot_sizes), for the whole batch at once. The numba
            # kernel skips an empty slot for ~1 ns, so with it the prefix branches gain nothing
            # measurable and only cost compile time: one loop over the whole list.
            dtype = reps.fire.x["pos"].dtype
            fused = self.fused(dtype, mode if batched else "map")
            sizes = search.slot_sizes(pl.idx.shape[-1])
            if _pairkernel.resolve(self.pair_kernel, dtype) == "numba":
                sizes = sizes[:1]
            loops = [] if fused else [inner_loop(m) for m in sizes]

            def outer_cond(c):
                reps, pl, k = c
                return (k < n_steps) & running_any(reps) & ~jnp.any(pl.error != 0)

            def outer_body(c):
                reps, pl, k = c
                if len(loops) == 1:
                    reps, pl, k, complete = loops[0](reps, pl, k)
                else:
                    need = jnp.max(pl.count)
                    branch = jnp.sum(jnp.asarray(sizes[1:]) >= need)   # sizes descend
                    reps, pl, k, complete = jax.lax.switch(branch, loops, reps, pl, k)
                reps, pl = jax.lax.cond(complete, lambda r, p: (r, p), rebuild, reps, pl)
                return reps, pl, k

            s, box = vm(self.state_of)(reps)
            complete = jnp.all(vm(search.is_complete)(s, box, pl))
            reps, pl = jax.lax.cond(complete, lambda r, p: (refresh(r, p), p), rebuild, reps, pl)
            if fused:
                return fused_loop(reps, pl, params, n_steps, p_axes, batched, unit, rebuild)
            reps, pl, _ = jax.lax.while_loop(outer_cond, outer_body, (reps, pl, jnp.int32(0)))
            return reps, pl

        def fused_loop(reps, pl, params, n_steps, p_axes, batched, unit, rebuild):
            """The outer loop around ``fire_inner``: each replica steps until its own list is
            incomplete (or it stops, or has taken ``n_steps`` in this call); then, if any list
            is incomplete, every list is re-pruned (or the caller rebuilds the outer lists)."""
            def inner_one(rep, p, pl_r, k):
                rep, taken, complete = self.fire_inner(rep, p, pl_r, unit,
                                                       jnp.maximum(n_steps - k, 0))
                return rep, k + taken, complete

            if batched:
                p_b = Params(*(None if ax is None else a for a, ax in zip(params, p_axes)))

                def inner_all(reps, pl, k):
                    def one(xs):
                        r, pl_r, pb, k_r = xs
                        p = Params(*(a if ax is None else b
                                     for a, b, ax in zip(params, pb, p_axes)))
                        return jax.lax.cond(r.status == Status.RUNNING,
                                            lambda r, k_r: inner_one(r, p, pl_r, k_r),
                                            lambda r, k_r: (r, k_r, jnp.bool_(True)), r, k_r)
                    return jax.lax.map(one, (reps, pl, p_b, k))
                k0 = jnp.zeros(reps.status.shape, jnp.int32)
            else:
                def inner_all(reps, pl, k):
                    return inner_one(reps, params, pl, k)
                k0 = jnp.int32(0)

            def cond(c):
                reps, pl, k = c
                go = jnp.any((reps.status == Status.RUNNING) & (k < n_steps))
                return go & ~jnp.any(pl.error != 0)

            def body(c):
                reps, pl, k = c
                reps, k, complete = inner_all(reps, pl, k)
                reps, pl = jax.lax.cond(jnp.all(complete), lambda r, p: (r, p), rebuild,
                                        reps, pl)
                return reps, pl, k

            return jax.lax.while_loop(cond, body, (reps, pl, k0))[:2]

        return jax.jit(run)


