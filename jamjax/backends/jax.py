"""The JAX engine: the reference. Pure JAX, every term, jit/vmap/grad, any device.

A batch of replicas is minimised by one compiled loop (``lax.while_loop``) that steps FIRE 2.0
(``jamjax.minimize.fire``) or damped dynamics on the generalised coordinates of
``jamjax.minimize.problem``, with the contact forces of ``jamjax.physics.pairs`` (plus
``physics.walls`` for a column) over the device pair lists of ``jamjax.neighbors.device``. The
lists are re-pruned and rebuilt inside the loop, decided once for the whole batch outside any
``vmap`` (a ``lax.cond`` under ``vmap`` becomes a select and would rebuild every step); only an
overflow returns to the host, to reallocate.

A batch steps as one ``vmap`` on accelerators, and on CPU (``batching = "auto"``) replica by
replica inside the compiled loop (``lax.map``, a stopped replica skipped), where XLA's batched
gathers and scatters make a vmapped step slower than B single ones. On CPU the loop is compiled
with XLA's YNNPACK fusions off (``jax.jit``'s ``compiler_options``, this function only): with
them a FIRE step at N = 2000 took 1.5x longer (benchmarks/step_profile.py).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._x64 import x64
from ..minimize.fire import FireState, damped_step, fire_init, fire_step
from ..minimize.problem import UNJAMMED_FORCE, Params, Problem, Status, box_mass, residuals
from ..neighbors import device
from ..physics import box as boxes
from ..physics import law
from ..physics.pairs import forces_and_virial
from ..physics.walls import column_forces
from .base import Report

__all__ = ["JaxEngine", "BATCHING"]

BATCHING = ("auto", "vmap", "map")
EXPECTED_PHI = 0.68     # a packing compressed at fixed pressure is sized for this density
START_SLACK = 1.3       # extra outer-list capacity while a random start rearranges ...
INNER_SLACK = 1.0       # ... but none for the inner list: each of its slots costs every step
#                         (an overflow reallocates, with START_SLACK, and recompiles)
_CPU_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}


class Aux(NamedTuple):
    pressure: jax.Array
    mean_force: jax.Array
    max_force: jax.Array
    energy: jax.Array
    n_contacts: jax.Array
    deviatoric: jax.Array | None = None   # triclinic: max_ab |σ_ab − P δ_ab|, else None


class Replica(NamedTuple):
    fire: FireState
    box_ref: jax.Array    # (d,) L_ref, or (d, d) H_ref (Problem.tilted)
    status: jax.Array     # () int32 Status


class JaxState(NamedTuple):
    reps: Replica         # batched
    lists: device.DeviceLists
    params: Params        # device arrays
    radii: jax.Array


# --------------------------------------------------------------------------- one replica


def _mass(problem: Problem, box_ref):
    if problem.tilted:
        return box_mass(problem.box_mass, jnp.prod(jnp.diagonal(box_ref)))
    return box_mass(problem.box_mass, jnp.prod(box_ref))


def deformation(problem: Problem, xb, mass):
    """T of a box matrix H = T H_ref from the box coordinates ``xb`` (``minimize.problem``)."""
    d = problem.dim
    if problem.box_dof == "none":
        return jnp.eye(d, dtype=mass.dtype)
    if problem.box_dof == "isotropic":
        return jnp.exp(xb[0] / mass) * jnp.eye(d, dtype=xb.dtype)
    rows, cols = boxes.upper_indices(d)
    values = jnp.concatenate([jnp.exp(xb[:d] / mass), xb[d:] / mass])
    return jnp.zeros((d, d), xb.dtype).at[rows, cols].set(values)


def coordinates(problem: Problem, x, box_ref):
    """(fractional positions, box) from FIRE's coordinates."""
    if problem.tilted:
        s = x["pos"] @ jnp.linalg.inv(box_ref).T
        return s, deformation(problem, x["box"], _mass(problem, box_ref)) @ box_ref
    s = x["pos"] / box_ref
    if problem.n_box == 0:
        return s, box_ref
    return s, box_ref * jnp.exp(x["box"] / _mass(problem, box_ref))


def _tilted_generalised(problem: Problem, params: Params, res, box, box_ref):
    """(−∂H/∂pos, −∂H/∂box, P, max_ab |σ_ab − P δ_ab|) in a box matrix (``minimize.problem``):
    −∂H/∂pos = F_i T and −∂H/∂T = (W − Π V I) T⁻ᵀ, taken along the box coordinates."""
    d, mass = problem.dim, _mass(problem, box_ref)
    T = box @ jnp.linalg.inv(box_ref)
    volume = jnp.prod(jnp.diagonal(box))
    W = res.virial
    pressure = law.virial_pressure(jnp.trace(W), d, volume)
    deviatoric = jnp.max(jnp.abs(W / volume - pressure * jnp.eye(d, dtype=W.dtype)))
    if problem.box_dof == "none":
        f_box = jnp.zeros(0, W.dtype)
    elif problem.box_dof == "isotropic":
        f_box = law.box_force(jnp.trace(W)[None], d, params.pressure, volume) / mass
    else:
        G = (W - params.pressure * volume * jnp.eye(d, dtype=W.dtype)) @ jnp.linalg.inv(T).T
        rows, cols = boxes.upper_indices(d)
        chain = jnp.concatenate([jnp.diagonal(T), jnp.ones(len(rows) - d, W.dtype)])
        f_box = G[rows, cols] * chain / mass
    return res.force @ T, f_box, pressure, deviatoric


def force_fn(problem: Problem, params: Params, box_ref, idx, unit_alpha=None):
    """Generalised forces and Aux at FIRE coordinates x (``minimize.problem``)."""
    def force(x):
        s, box = coordinates(problem, x, box_ref)
        res = forces_and_virial(s, box, params.radii, params.alpha, idx, unit_alpha, problem.law)
        if problem.tilted:
            f_pos, f_box, pressure, dev = _tilted_generalised(problem, params, res, box, box_ref)
            aux = Aux(pressure, res.force_sum / jnp.maximum(res.n_contacts, 1.0),
                      jnp.sqrt(jnp.max(jnp.sum(res.force**2, axis=-1))), res.energy,
                      res.n_contacts, dev if problem.box_dof == "triclinic" else None)
            return {"pos": f_pos, "box": f_box}, aux
        if problem.column is not None:
            f_ext, u_ext, f_wall, n_wall = column_forces(s, box, params.radii, params.alpha,
                                                         problem.column, unit_alpha)
            res = res._replace(force=res.force + f_ext, energy=res.energy + u_ext,
                               force_sum=res.force_sum + f_wall,
                               n_contacts=res.n_contacts + n_wall)
        volume = jnp.prod(box)
        if problem.box_dof == "isotropic":
            f_box = law.box_force(jnp.sum(res.virial, keepdims=True), problem.dim,
                                  params.pressure, volume)
        elif problem.box_dof == "orthorhombic":
            f_box = law.box_force(res.virial, 1, params.pressure, volume)
        else:
            f_box = jnp.zeros(0, s.dtype)
        mean_f = res.force_sum / jnp.maximum(res.n_contacts, 1.0)
        max_f = jnp.sqrt(jnp.max(jnp.sum(res.force**2, axis=-1)))
        gen = {"pos": res.force * (box / box_ref), "box": f_box / _mass(problem, box_ref)}
        pressure = law.virial_pressure(jnp.sum(res.virial), problem.dim, volume)
        return gen, Aux(pressure, mean_f, max_f, res.energy, res.n_contacts)
    return force


def step_limit(problem: Problem, box_ref):
    """Per-element step factors: each droplet moves at most ``max_step`` (reduced length),
    the box's ln L at most ``max_box_step``."""
    cfg = problem.fire

    def limit(dx):
        d_pos = jnp.sqrt(jnp.sum(dx["pos"] ** 2, axis=-1, keepdims=True))
        out = {"pos": jnp.minimum(1.0, cfg.max_step / jnp.maximum(d_pos, 1e-300)),
               "box": jnp.ones_like(dx["box"])}
        if problem.n_box:
            d_box = jnp.abs(dx["box"]) / _mass(problem, box_ref)
            out["box"] = jnp.minimum(1.0, cfg.max_box_step / jnp.maximum(d_box, 1e-300))
        return out
    return limit


def status_of(problem: Problem, rep: Replica, params: Params):
    """The new status of a running replica (``minimize.problem``'s convergence test)."""
    aux = rep.fire.aux
    res_f, res_p = residuals(aux.max_force, aux.mean_force, aux.n_contacts, aux.pressure,
                             params.pressure, problem.n_box, jnp, aux.deviatoric)
    finite = jnp.isfinite(aux.energy) & jnp.isfinite(aux.max_force) & jnp.isfinite(aux.pressure)
    converged = (((res_f < params.tol) | (aux.max_force < params.force_tol))
                 & (res_p < params.pressure_tol))
    if not problem.n_box:
        converged = converged | (aux.mean_force < UNJAMMED_FORCE)
    status = jnp.where(~finite, Status.DIVERGED,
                       jnp.where(converged, Status.CONVERGED,
                                 jnp.where(rep.fire.step >= params.max_steps, Status.STEP_CAP,
                                           Status.RUNNING)))
    return jnp.where(rep.status == Status.RUNNING, status, rep.status).astype(jnp.int32)


def init_replica(problem: Problem, s, box, params: Params) -> Replica:
    """A replica at rest at (s, box); its forces are computed when a run starts."""
    x = {"pos": s @ box.T if problem.tilted else s * box,
         "box": jnp.zeros(problem.n_box, s.dtype)}
    aux = Aux(*(jnp.zeros((), s.dtype) for _ in Aux._fields[:5]),
              jnp.zeros((), s.dtype) if problem.box_dof == "triclinic" else None)
    zeros = jax.tree_util.tree_map(jnp.zeros_like, x)
    fire = fire_init(x, zeros, aux, params.dt_max, problem.fire)
    return Replica(fire, box, jnp.asarray(Status.RUNNING, jnp.int32))


def _damped_masses(problem: Problem, params: Params, box_ref):
    """damped_md: mass ∝ R³ and Stokes drag ∝ R per droplet (⟨R⟩ has mass 1); the box
    coordinate is a piston of unit mass and the same drag."""
    r = params.radii[..., None] if jnp.ndim(params.radii) else params.radii
    one = jnp.ones((), box_ref.dtype)
    return {"pos": r**3, "box": one}, {"pos": problem.drag * r, "box": problem.drag * one}


# --------------------------------------------------------------------------- the loop


@functools.lru_cache(maxsize=1)
def _cpu_compiler_options() -> tuple:
    """``_CPU_OPTIONS`` where this XLA knows them, else none."""
    try:
        jax.jit(lambda x: x + 1, compiler_options=_CPU_OPTIONS)(np.zeros(1))
    except jax.errors.JaxRuntimeError:
        return ()
    return tuple(_CPU_OPTIONS.items())


@functools.lru_cache(maxsize=32)
def _runner(problem: Problem, mode: str, compiler_options: tuple):
    """``run(reps, lists, params, n_steps) -> (reps, lists, k)``, jitted, all arguments batched:
    up to ``n_steps`` steps (k taken), returning early when every replica has stopped or a list
    overflowed (``lists.error``). Forces are recomputed on entry."""
    spec = problem.pairs

    def step_one(rep: Replica, params: Params, idx, unit, masked):
        force = force_fn(problem, params, rep.box_ref, idx, unit)
        limit = step_limit(problem, rep.box_ref)
        if problem.integrator == "damped_md":
            mass, drag = _damped_masses(problem, params, rep.box_ref)
            new = damped_step(rep.fire, force, params.dt_max, limit, mass, drag)
        else:
            new = fire_step(rep.fire, force, params.dt_max, limit, problem.fire)
        if not masked:   # one replica: the loop only steps it while it is running
            return rep._replace(fire=new)
        running = rep.status == Status.RUNNING
        return rep._replace(fire=jax.tree_util.tree_map(lambda a, b: jnp.where(running, a, b),
                                                        new, rep.fire))

    def refresh_one(rep: Replica, params: Params, idx, unit):
        F, aux = force_fn(problem, params, rep.box_ref, idx, unit)(rep.fire.x)
        return rep._replace(fire=rep.fire._replace(force=F, aux=aux))

    def state_one(rep: Replica):
        return coordinates(problem, rep.fire.x, rep.box_ref)

    def loop(reps, pl, params: Params, n_steps, p_axes, batched):
        # Princen's α = 1 for every replica: decided once per call, outside any vmap, so the
        # force kernel skips the power at run time (``physics.pairs.pair_force``)
        unit = jnp.all(params.alpha == 1.0)

        def vm(f, in_axes=0):
            return jax.vmap(f, in_axes=in_axes) if batched else f

        def step_all(reps, idx):
            if not batched or mode == "vmap":
                return vm(lambda r, p, i: step_one(r, p, i, unit, batched), (0, p_axes, 0))(
                    reps, params, idx)
            # lax.map: each running replica stepped unbatched, a stopped one skipped
            p_b = Params(*(None if ax is None else a for a, ax in zip(params, p_axes)))

            def one(xs):
                r, i, pb = xs
                p = Params(*(a if ax is None else b for a, b, ax in zip(params, pb, p_axes)))
                return jax.lax.cond(r.status == Status.RUNNING,
                                    lambda r: step_one(r, p, i, unit, False), lambda r: r, r)
            return jax.lax.map(one, (reps, idx, p_b))

        def with_status(reps, ok=True):
            status = vm(functools.partial(status_of, problem), (0, p_axes))(reps, params)
            return reps._replace(status=jnp.where(ok, status, reps.status))

        def refresh(reps, pl):
            reps = vm(lambda r, p, i: refresh_one(r, p, i, unit), (0, p_axes, 0))(
                reps, params, pl.inner)
            return with_status(reps, ~jnp.any(pl.error != 0))

        def rebuild(reps, pl):
            s, box = vm(state_one)(reps)
            outer_ok = jnp.all(vm(functools.partial(device.outer_valid, spec))(s, box, pl))
            pl = jax.lax.cond(outer_ok, lambda pl: pl,
                              lambda pl: vm(functools.partial(device.rebuild_outer, spec))(
                                  s, box, pl), pl)
            pl = vm(functools.partial(device.prune, spec), (0, 0, p_axes.radii, 0))(
                s, box, params.radii, pl)
            return refresh(reps, pl), pl

        def running_any(reps):
            return jnp.any(reps.status == Status.RUNNING)

        def inner_cond(c):
            reps, pl, k, complete = c
            return (k < n_steps) & complete & running_any(reps)

        def inner_body(c):
            reps, pl, k, _ = c
            reps = step_all(reps, pl.inner)
            s, box = vm(state_one)(reps)
            complete = jnp.all(vm(functools.partial(device.is_complete, spec))(s, box, pl))
            # the new forces are exact only if the list is still complete; if not, the status
            # is decided after the rebuild
            return with_status(reps, complete), pl, k + 1, complete

        def outer_cond(c):
            reps, pl, k = c
            return (k < n_steps) & running_any(reps) & ~jnp.any(pl.error != 0)

        def outer_body(c):
            reps, pl, k, complete = jax.lax.while_loop(inner_cond, inner_body,
                                                       (*c, jnp.bool_(True)))
            reps, pl = jax.lax.cond(complete, lambda r, p: (r, p), rebuild, reps, pl)
            return reps, pl, k

        s, box = vm(state_one)(reps)
        complete = jnp.all(vm(functools.partial(device.is_complete, spec))(s, box, pl))
        reps, pl = jax.lax.cond(complete, lambda r, p: (refresh(r, p), p), rebuild, reps, pl)
        return jax.lax.while_loop(outer_cond, outer_body, (reps, pl, jnp.int32(0)))

    def run(reps, pl, params: Params, n_steps):
        radii_axis = 0 if params.radii.ndim > 1 else None
        p_axes = Params(0, 0, 0, 0, 0, radii_axis, 0, 0)
        if reps.status.shape[0] == 1:
            # one replica (jam, relax): the loop without the batch axis (vmap over a batch of
            # one and the per-step masking cost ~40 % of a step on CPU)
            one = jax.tree_util.tree_map(lambda a: a[0], (reps, pl))
            p_one = Params(*(a if ax is None else a[0] for a, ax in zip(params, p_axes)))
            reps, pl, k = loop(*one, p_one, n_steps, Params(*(None,) * len(Params._fields)),
                               False)
            return (*jax.tree_util.tree_map(lambda a: a[None], (reps, pl)), k)
        return loop(reps, pl, params, n_steps, p_axes, True)

    return jax.jit(run, compiler_options=dict(compiler_options) or None)


@functools.lru_cache(maxsize=32)
def _init_fn(problem: Problem, batched_radii: bool):
    p_axes = Params(0, 0, 0, 0, 0, 0 if batched_radii else None, 0, 0)
    return jax.jit(jax.vmap(functools.partial(init_replica, problem), in_axes=(0, 0, p_axes)))


@functools.lru_cache(maxsize=32)
def _state_fn(problem: Problem):
    return jax.jit(jax.vmap(lambda rep: coordinates(problem, rep.fire.x, rep.box_ref)))


# --------------------------------------------------------------------------- the engine


@dataclasses.dataclass(frozen=True)
class JaxEngine:
    """``jamjax.backends.base.Engine`` in JAX, on JAX's default device; its methods run in
    64-bit mode (``dtype`` float32 arrays stay float32).

    ``batching``: ``"vmap"``, ``"map"`` (replica by replica inside the compiled loop) or
    ``"auto"`` (map on CPU, vmap elsewhere). ``compiler_options``: XLA options for the
    compiled loop, as ``((name, value), ...)``; None: YNNPACK's fusions off on CPU."""

    problem: Problem
    dtype: type = jnp.float64
    batching: str = "auto"
    compiler_options: tuple | None = None
    name = "jax"

    def __post_init__(self):
        if self.batching not in BATCHING:
            raise ValueError(f"batching = {self.batching!r}: one of {', '.join(BATCHING)}")

    @property
    def mode(self) -> str:
        if self.batching != "auto":
            return self.batching
        return "map" if jax.default_backend() == "cpu" else "vmap"

    def _run(self):
        options = self.compiler_options
        if options is None:
            options = _cpu_compiler_options() if jax.default_backend() == "cpu" else ()
        return _runner(self.problem, self.mode, tuple(options))

    def _device(self, x, dtype=None):
        return jax.device_put(np.asarray(x, dtype or self.dtype))

    def _params(self, params: Params, radii) -> Params:
        f = self._device
        return Params(f(params.pressure), f(params.alpha), f(params.tol), f(params.dt_max),
                      f(params.max_steps, np.int32), radii, f(params.force_tol),
                      f(params.pressure_tol))

    def _steps(self, state: JaxState, n_steps: int) -> JaxState:
        run, spec = self._run(), self.problem.pairs
        reps, pl = state.reps, state.lists
        left = int(n_steps)
        while True:
            reps, pl, k = run(reps, pl, state.params, np.int32(left))
            left -= int(k)
            if not np.any(np.asarray(pl.error) != 0):
                return state._replace(reps=reps, lists=pl)
            s, box = _state_fn(self.problem)(reps)     # an overflow: bigger lists, go on
            pl = device.allocate(spec, s, box, state.radii, slack=START_SLACK)

    @x64
    def start(self, s, box, radii, params: Params) -> JaxState:
        pb = self.problem
        if pb.tilted and np.ndim(box) == 2:     # side lengths given for a box matrix
            box = np.stack([np.diag(b) for b in np.asarray(box, np.float64)])
        s, box, radii = self._device(s), self._device(box), self._device(radii)
        p = self._params(params, radii)
        shrink = 1.0
        if pb.n_box:   # a random start densifies to φ ≈ 0.64–0.7: size the lists for that
            r = np.broadcast_to(np.asarray(radii, np.float64), (s.shape[0], pb.n))
            v = np.asarray(box)
            v = np.prod(np.diagonal(v, axis1=1, axis2=2) if pb.tilted else v, axis=1)
            phi0 = np.sum(law.sphere_volume(r, pb.dim), axis=1) / v
            shrink = min(1.0, float(np.max(phi0)) / EXPECTED_PHI) ** (1.0 / pb.dim)
        pl = device.allocate(pb.pairs, s, box, radii, shrink=shrink, slack=START_SLACK,
                             inner_slack=INNER_SLACK)
        reps = _init_fn(pb, jnp.ndim(radii) > 1)(s, box, p)
        return self._steps(JaxState(reps, pl, p, radii), 0)

    @x64
    def restage(self, state: JaxState, params: Params) -> JaxState:
        s, box = _state_fn(self.problem)(state.reps)
        if self.problem.box_dof == "triclinic":     # tilts past half a side: the box flipped
            s, box = (self._device(a) for a in boxes.flip_batch(np.asarray(s), np.asarray(box)))
        p = self._params(params, state.radii)
        reps = _init_fn(self.problem, jnp.ndim(state.radii) > 1)(s, box, p)
        return self._steps(state._replace(reps=reps, params=p), 0)

    @x64
    def run(self, state: JaxState, n_steps: int) -> JaxState:
        return self._steps(state, n_steps)

    @x64
    def report(self, state: JaxState) -> Report:
        reps = jax.device_get(state.reps)
        aux = reps.fire.aux
        target = np.asarray(state.params.pressure)
        res_f, res_p = residuals(np.asarray(aux.max_force), np.asarray(aux.mean_force),
                                 np.asarray(aux.n_contacts), np.asarray(aux.pressure), target,
                                 self.problem.n_box, np,
                                 None if aux.deviatoric is None else np.asarray(aux.deviatoric))
        _, box = _state_fn(self.problem)(state.reps)
        return Report(np.asarray(reps.fire.step, np.int64), np.asarray(reps.status, np.int64),
                      res_f, res_p, np.asarray(aux.mean_force, np.float64),
                      np.asarray(aux.max_force, np.float64), np.asarray(aux.energy, np.float64),
                      np.asarray(box, np.float64))

    @x64
    def stop(self, state: JaxState, mask, status) -> JaxState:
        new = np.where(mask, status, np.asarray(state.reps.status)).astype(np.int32)
        return state._replace(reps=state.reps._replace(status=jax.device_put(new)))

    @x64
    def positions(self, state: JaxState):
        s, box = _state_fn(self.problem)(state.reps)
        return np.asarray(s, np.float64), np.asarray(box, np.float64)
