"""Command line: ``jamjax jam SCENE [--out DIR] [--set section.key=value ...]``,
``jamjax sweep SWEEP.toml --out DIR``, ``jamjax fit-alpha OBSERVED --scene SCENE --out DIR``,
``jamjax observe RESULTS_DIR --out DIR [--microscope paper|ideal|FILE.toml]``,
``jamjax shear RESULTS_DIR --strain GAMMA_MAX --steps K [--fixed volume|pressure] --out DIR``
and ``jamjax --version``.

With ``apps.sweep``, the only module that reads argv or the environment (``JAMJAX_CACHE_DIR``,
``XDG_CACHE_HOME``; README lists them). Errors in the input are printed as one line
(``jamjax: error: ...``) with exit status 2; a run that does not converge exits 1.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time
import warnings
from pathlib import Path

__all__ = ["main"]


def _compilation_cache() -> None:
    """Keep compiled minimisers between runs (JAX's persistent cache): a repeated or similar
    run skips most of its compile time. ``JAMJAX_CACHE_DIR`` overrides the location; set it to
    an empty string to turn the cache off. Set through JAX's environment variables, which JAX
    reads when it is imported, so that a run that never imports JAX (the numba engine) does not
    import it for this; a JAX already loaded is configured directly."""
    path = os.environ.get("JAMJAX_CACHE_DIR")
    if path is None:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        path = os.path.join(base, "jamjax", "jax")
    if not path:
        return
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return
    # every compiled function, however quick to compile: a run makes ~50 small ones (eager
    # array ops, list pruning, residuals) that together cost ~2.5 s to recompile
    settings = {"jax_compilation_cache_dir": path, "jax_persistent_cache_min_compile_time_secs": 0.0}
    jax = sys.modules.get("jax")
    for name, value in settings.items():
        if jax is not None:
            jax.config.update(name, value)
        else:
            os.environ[name.upper()] = str(value)


def _prng_settings() -> None:
    """A seed draws ``jax.random``'s numbers, in NumPy while JAX is not loaded
    (``jamjax.protocols.prng``, for JAX's default PRNG settings): JAX's own environment
    variables that change those draws import JAX, which reads them, so that a seed draws what
    JAX draws under them."""
    if any(name in os.environ for name in ("JAX_DEFAULT_PRNG_IMPL", "JAX_THREEFRY_PARTITIONABLE",
                                           "JAX_RANDOM_SEED_OFFSET")):
        import jax  # noqa: F401


def _parser() -> argparse.ArgumentParser:
    from importlib.metadata import version

    from ..scene import PRESETS

    ap = argparse.ArgumentParser(prog="jamjax", description=__doc__.splitlines()[0])
    ap.add_argument("--version", action="version", version=f"jamjax {version('jamjax')}")
    sub = ap.add_subparsers(dest="command", required=True)
    jam = sub.add_parser("jam", help="jam one packing of a scene and write its results")
    jam.add_argument("scene", help=f"preset name ({', '.join(PRESETS)}) or a scene TOML file")
    jam.add_argument("--out", type=Path, default=None,
                     help="results directory (default: jamjax-out/<scene>)")
    jam.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene key, e.g. --set particles.n=500 (repeatable)")
    jam.add_argument("--force", action="store_true",
                     help="replace an output directory that holds a different run")
    jam.add_argument("--quiet", action="store_true", help="no progress line")
    jam.add_argument("--threads", type=int, default=None, metavar="K",
                     help="threads stepping this one packing (numba engine; run.threads, "
                          "default 1): the same packing on any number; for many packings use "
                          "'jamjax sweep --workers' instead")
    fa = sub.add_parser("fit-alpha", help="infer the force-law exponent from observed contacts")
    fa.add_argument("observed", nargs="+", type=Path,
                    help="observations (pooled): observed.npz of 'jamjax observe', a directory "
                         "holding droplets.csv, facets.csv and volume.toml, or a table of areas "
                         "(area [um^2], reduced_radius [um]) such as a jam's contacts.npz")
    fa.add_argument("--scene", required=True,
                    help="scene giving the pressure, size distribution and sigma; its "
                         "material.alpha is the starting guess")
    fa.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scene key, or a microscope key (microscope.key=value)")
    fa.add_argument("--observe", choices=["areas", "forces"], default="areas",
                    help="what the observations are (default: areas, what an experiment measures)")
    fa.add_argument("--microscope", default=None,
                    help="observe the simulated packings through this microscope (paper, ideal "
                         "or a TOML file) before comparing; it sets the observation model")
    fa.add_argument("--fit-pressure", action="store_true",
                    help="fit the osmotic pressure together with alpha (the scene's is the "
                         "start): the droplets' force balance pins alpha, the areas' scale the "
                         "pressure; needs the droplets seen (observed.npz or a dataset directory)")
    fa.add_argument("--replicas", type=int, default=4, help="simulated packings (default 4)")
    fa.add_argument("--out", type=Path, required=True, help="results directory")
    fa.add_argument("--scan", type=int, default=9,
                    help="points in the loss scan along alpha (and, with --fit-pressure, along the "
                         "pressure) around the fit (0: none)")
    fa.add_argument("--force", action="store_true",
                    help="replace an output directory that holds a different fit")
    fa.add_argument("--quiet", action="store_true", help="no progress bars")
    ob = sub.add_parser("observe", help="record a packing as the paper's confocal microscope "
                                        "saw it (or another microscope)")
    ob.add_argument("results", type=Path, help="a results directory of 'jamjax jam'")
    ob.add_argument("--out", type=Path, required=True, help="output directory")
    ob.add_argument("--microscope", default="paper",
                    help="paper (default: the experiment's instrument), ideal (every contact, "
                         "exactly) or a microscope TOML file")
    ob.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a microscope key, e.g. --set microscope.detection_limit_voxels=4")
    ob.add_argument("--force", action="store_true")
    ob.add_argument("--quiet", action="store_true",
                    help="no progress output (observe has none; accepted as by every command)")
    sh = sub.add_parser("shear", help="shear a packing quasistatically (athermal, simple shear "
                                      "in xy) and write its stress-strain curve")
    sh.add_argument("results", type=Path, help="a results directory of 'jamjax jam'")
    sh.add_argument("--strain", type=float, required=True, metavar="GAMMA_MAX",
                    help="the largest strain (xy tilt over Ly)")
    sh.add_argument("--steps", type=int, required=True, metavar="K",
                    help="strain steps up to it (Δγ = GAMMA_MAX / K)")
    sh.add_argument("--fixed", choices=["volume", "pressure"], default="volume",
                    help="minimise each step at fixed volume (default) or at the packing's "
                         "pressure, the box scaling isotropically")
    sh.add_argument("--back", action="store_true",
                    help="shear back to 0 in K more steps (reversibility, hysteresis)")
    sh.add_argument("--keep", default=None, metavar="G1,G2,...",
                    help="strains whose packings to write (strain_<g>/; default: the largest)")
    sh.add_argument("--tolerance", type=float, default=None,
                    help="force tolerance of each step (default: the scene's run.tolerance)")
    sh.add_argument("--backend", default=None, help="engine (default: the scene's run.backend)")
    sh.add_argument("--event-threshold", type=float, default=None, metavar="X",
                    help="a stress drop above X times the pressure is a plastic event "
                         "(default 1e-4)")
    sh.add_argument("--flow-strain", type=float, default=None, metavar="G",
                    help="the yield stress is the mean stress at strains >= G (default: half "
                         "of --strain)")
    sh.add_argument("--out", type=Path, required=True, help="output directory")
    sh.add_argument("--force", action="store_true")
    sh.add_argument("--quiet", action="store_true", help="no progress bar")
    sw = sub.add_parser("sweep", help="run a grid of scene keys x seeds (resumable)")
    sw.add_argument("sweep", type=Path, help="sweep TOML file")
    sw.add_argument("--out", type=Path, required=True, help="results directory")
    sw.add_argument("--workers", type=int, default=1,
                    help="local worker processes, one core each (default 1); for one large "
                         "packing on several cores: 'jamjax jam --threads'")
    where = sw.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="submit batches to this Dask scheduler (workers must see --out)")
    where.add_argument("--dask", action="store_true",
                       help="start a local Dask cluster with --workers processes")
    sw.add_argument("--force", action="store_true", help="replace a directory holding another sweep")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def _error(msg: str, code: int = 2) -> int:
    print(f"jamjax: error: {msg}", file=sys.stderr)
    return code


def _refused(err: Exception, out) -> int:
    """The one line for a bad input (a SceneError) or an output directory that cannot be
    written (``out``); exit status 2."""
    from jamjax.io import ResultsExist

    if isinstance(err, OSError) and not isinstance(
            err, (ResultsExist, PermissionError, NotADirectoryError)):
        return _error(f"{out}: {err.strerror or err}")
    return _error(str(err))


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "sweep":
        return _sweep(args)
    if args.command == "fit-alpha":
        return _fit_alpha(args)
    if args.command == "observe":
        return _observe(args)
    if args.command == "shear":
        return _shear(args)
    t_start = time.perf_counter()
    import jamjax
    from jamjax import io

    _compilation_cache()
    _prng_settings()
    try:
        overrides = jamjax.parse_overrides(args.overrides)
        if args.threads is not None:
            overrides["run.threads"] = args.threads
        scene = jamjax.load_scene(args.scene, overrides)
    except jamjax.SceneError as err:
        return _error(str(err))
    out = args.out or Path("jamjax-out") / scene.name
    marker = {"scene_spec": io.to_json(scene.to_dict())}
    _agg()
    try:
        with io.atomic_directory(out, force=args.force, same_run=marker) as tmp, \
                warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            packing = jamjax.jam(scene, progress=not args.quiet)
            data = io.write_results(packing, tmp, extra=lambda: {
                "process_wall_s": time.perf_counter() - t_start,
                "warnings": [str(w.message) for w in caught]})
    except (jamjax.SceneError, OSError) as err:
        return _refused(err, out)
    for w in caught:
        print(f"jamjax: warning: {w.message}", file=sys.stderr)
    if scene.column:
        col = data["column"]
        hyd = col["hydrostatic"].get("max_deviation")
        slab = col["slab"]
        slab_text = (f"slab at {slab['pressure_Pa']:g} Pa ({slab['depth_um']:.0f} µm deep): phi = "
                     f"{slab['phi']:.4f}, Z = {slab['Z']:.3f}, n = {slab['fit_n']:.3f} ± "
                     f"{slab['fit_n_err']:.3f}" if "fit_n" in slab else slab.get("error", ""))
        print(f"{out}: {'converged' if data['converged'] else data['status']} in {data['steps']} "
              f"steps, {data['wall_s']:.1f} s; column {col['surface_height_um']:.0f} µm high, "
              f"phi = {data['phi']:.4f}, bottom pressure {data['pressure_Pa']:.4g} Pa, hydrostatic "
              f"check {'-' if hyd is None else f'{hyd:.2%}'}; {slab_text}")
        return 0 if data["converged"] else 1
    print(f"{out}: {'converged' if data['converged'] else data['status']} in {data['steps']} steps, "
          f"{data['wall_s']:.1f} s ({data['backend']}); phi = {data['phi']:.4f}, "
          f"Z = {data['Z_no_rattlers']:.3f} (no rattlers), P = {data['pressure_Pa']:.4g} Pa, "
          f"n = {data['fit_n']:.3f} ± {data['fit_n_err']:.3f}")
    return 0 if data["converged"] else 1


def _agg() -> None:
    """The CLI draws into files only: matplotlib's Agg backend (set before pyplot loads)."""
    os.environ.setdefault("MPLBACKEND", "Agg")


def _microscope_overrides(items):
    """--set microscope.key=value items, as a dict (another section is refused)."""
    import jamjax

    overrides = jamjax.parse_overrides(items)
    for key in overrides:
        if not key.startswith("microscope."):
            raise jamjax.SceneError(f"--set {key}: only microscope.* keys apply here")
    return overrides


def _observe(args) -> int:
    _agg()
    import json

    import numpy as np

    import jamjax
    from jamjax import io, microscope
    from jamjax.io import plots
    from jamjax.observations import Observed, write_dataset

    try:
        m = microscope.load_microscope(args.microscope, _microscope_overrides(args.overrides))
        packing = io.read_results(args.results)
        o = microscope.observe(packing, m)
        with io.atomic_directory(args.out, force=args.force) as tmp:
            data = o.to_json()
            data["results"] = str(args.results)
            with io.atomic_write(tmp / "observed.json", "w") as fh:
                json.dump(io.to_json(data), fh, indent=2)
                fh.write("\n")
            sigma = packing.units.sigma_N_per_m
            with io.atomic_write(tmp / "observed.npz") as fh:
                np.savez_compressed(fh, sigma=np.float64(sigma), **o.arrays())
            if o.n_forces_seen >= 10:
                write_dataset(tmp / "dataset", Observed.from_observation(o, sigma))
            title = packing.scene.name if packing.scene is not None else ""
            plots.plot_observed(o, tmp / "pf_observed.png", title=title)
            plots.plot_slice(o, packing, tmp / "slice.png")
    except (jamjax.SceneError, OSError) as err:
        return _refused(err, args.out)
    print(f"{args.out}: microscope '{m.name}' saw {o.n_droplets_seen} droplets "
          f"({o.n_droplets_balanced} wholly inside) and {o.n_forces_seen} forces "
          f"({o.forces_per_droplet:.2f} per droplet); n = {o.fit.n:.3f} ± {o.fit.n_err:.3f} "
          f"(max. likelihood), {o.fit_lsq[0]:.3f} ± {o.fit_lsq[1]:.3f} (least squares, "
          f"{m.lsq_bins} bins); phi seen = {o.phi_seen:.4f}")
    return 0


def _shear(args) -> int:
    """``jamjax shear``: read the packing, shear it, write shear.json, shear.png, shear.gsd and
    the packings kept."""
    _agg()
    t_start = time.perf_counter()
    import jamjax
    from jamjax import io
    from jamjax import aqs
    from jamjax.io.shear import write_shear

    _compilation_cache()
    try:
        path = aqs.strain_path(args.strain, args.steps, back=args.back)
        keep = ([float(x) for x in args.keep.split(",") if x.strip()] if args.keep
                else [float(args.strain)])
    except ValueError as err:
        text = str(err)
        return _error(text if text.startswith("--") else f"--keep = {args.keep!r}: {text}")
    for name, value in (("--tolerance", args.tolerance), ("--event-threshold",
                                                          args.event_threshold)):
        if value is not None and not value > 0:
            return _error(f"{name} = {value!r}: must be > 0")
    if args.flow_strain is not None and not abs(args.flow_strain) <= abs(args.strain):
        return _error(f"--flow-strain = {args.flow_strain!r}: must lie within --strain")
    options = {} if args.event_threshold is None else {"event_threshold": args.event_threshold}
    try:
        packing = io.read_results(args.results)
        with io.atomic_directory(args.out, force=args.force) as tmp, \
                warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = aqs.shear(packing, path, fixed=args.fixed, keep=keep,
                               tolerance=args.tolerance, backend=args.backend,
                               progress=not args.quiet, **options)
            data = write_shear(result, tmp, flow_strain=args.flow_strain, extra={
                "results": str(args.results), "process_wall_s": time.perf_counter() - t_start,
                "warnings": [str(w.message) for w in caught]})
    except (jamjax.SceneError, ValueError, OSError) as err:
        return _refused(err, args.out)
    for w in caught:
        print(f"jamjax: warning: {w.message}", file=sys.stderr)
    pred = data["shear_modulus_predicted_Pa"]
    print(f"{args.out}: {len(path)} steps at fixed {args.fixed} to γ = {args.strain:g} "
          f"({data['wall_s']:.1f} s); G = {data['shear_modulus_Pa']:.4g} Pa"
          + (f" (mechanics: {pred:.4g} Pa)" if pred is not None else "")
          + f", yield stress {data['yield_stress_Pa']:.4g} ± {data['yield_stress_err_Pa']:.2g} Pa, "
          f"{data['n_events']} plastic events")
    return 0 if all(data["converged"]) else 1


def _fit_alpha(args) -> int:
    _agg()
    import json

    import numpy as np

    import jamjax
    from jamjax import inference, io
    from jamjax.io import plots

    _compilation_cache()
    if args.replicas < 1:
        return _error(f"--replicas = {args.replicas}: must be >= 1")
    if args.scan < 0:
        return _error(f"--scan = {args.scan}: must be >= 0")
    progress = not args.quiet
    if progress:
        from tqdm.auto import tqdm

        say = lambda m: tqdm.write(m, file=sys.stderr)  # noqa: E731
    else:
        say = lambda m: None  # noqa: E731
    try:
        overrides = jamjax.parse_overrides(args.overrides)
        micro = {k: v for k, v in overrides.items() if k.startswith("microscope.")}
        scene = jamjax.load_scene(args.scene, {k: v for k, v in overrides.items()
                                               if k not in micro})
        m = None
        if args.microscope is not None or micro:
            from jamjax.microscope import load_microscope

            m = load_microscope(args.microscope or "paper", micro)
        observed = inference.load_observed(args.observed)
        with io.atomic_directory(args.out, force=args.force) as tmp:
            fit = inference.fit_alpha(observed, scene, observation=args.observe,
                                      replicas=args.replicas, microscope=m,
                                      fit_pressure=args.fit_pressure, log=say,
                                      progress=progress)
            data = fit.to_json()
            scan = _scan(args, fit, observed, scene, m, say, progress)
            if scan is not None:
                data["scan"] = scan
            data.update(scene=scene.to_dict(), observed=[str(p) for p in args.observed],
                        replicas=args.replicas, n_observed=int(observed.values(
                            fit.observation, scene.material.interfacial_tension_N_per_m).size))
            with io.atomic_write(tmp / "fit.json", "w") as fh:
                json.dump(io.to_json(data), fh, indent=2)
            plots.plot_fit(fit, observed.values(fit.observation,
                                                scene.material.interfacial_tension_N_per_m),
                           inference.simulated_values(fit.packings, fit.observation, m), scan,
                           path_prefix=str(tmp) + "/")
    except (jamjax.SceneError, OSError) as err:
        return _refused(err, args.out)
    except RuntimeError as err:        # a replica that did not converge: nothing is written
        return _error(str(err), 1)
    print(f"{args.out}: {inference.summary_line(fit)}")
    if not fit.converged:
        print(f"jamjax: warning: the fit {fit.status}; fit.json holds its best point",
              file=sys.stderr)
    return 0 if fit.converged else 1


def _scan(args, fit, observed, scene, m, say, progress):
    """The loss scan around the fit: along alpha (fit ± 0.4, kept inside ALPHA_RANGE) and, for
    a joint fit, along the pressure (fit × 2^±1) at the fitted alpha."""
    import numpy as np

    from jamjax import inference

    if not args.scan:
        return None
    lo, hi = inference.ALPHA_RANGE
    a_lo, a_hi = max(lo, fit.alpha - 0.4), min(hi, fit.alpha + 0.4)
    if a_lo > fit.alpha - 0.4 or a_hi < fit.alpha + 0.4:
        say(f"loss scan keeps to alpha in [{lo:g}, {hi:g}] (inference.ALPHA_RANGE: relaxations "
            "outside take 10-100x the steps)")
    alphas = np.linspace(a_lo, a_hi, args.scan)
    at = scene.updated({"material.alpha": fit.alpha} if fit.pressure_Pa is None else
                       {"material.alpha": fit.alpha, "state.pressure_Pa": fit.pressure_Pa})
    pressures = (fit.pressure_Pa * np.geomspace(0.5, 2.0, args.scan)
                 if fit.pressure_Pa is not None else ())
    say(f"loss scan over alpha in [{a_lo:.2f}, {a_hi:.2f}]"
        + (f" and the pressure in [{pressures[0]:.4g}, {pressures[-1]:.4g}] Pa"
           if len(pressures) else ""))
    weights = None if fit.terms is None else (fit.terms["tau"], fit.terms["force_balance_variance"])
    loss = inference.loss_scan(fit.packings, observed, at, alphas, m, pressures=pressures,
                               fit_pressure=fit.pressure_Pa is not None, weights=weights,
                               progress=progress)
    return {"alpha": alphas.tolist(), "pressure_Pa": [float(P) for P in pressures], "loss": loss}


def _sweep(args) -> int:
    if args.workers < 1:
        return _error(f"--workers = {args.workers}: must be >= 1")
    import jamjax
    from jamjax.apps import sweep

    _compilation_cache()
    _prng_settings()
    try:
        spec = sweep.load_sweep(args.sweep)
    except jamjax.SceneError as err:
        return _error(str(err))
    client = cluster = None
    try:
        if args.scheduler or args.dask:
            try:
                from distributed import Client, LocalCluster
            except ImportError:
                return _error("--scheduler/--dask need dask.distributed "
                              "(pip install 'jamjax[dask]')")
            if args.scheduler:
                client = Client(args.scheduler)
            else:
                cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1,
                                       processes=True, dashboard_address=None)
                client = Client(cluster)
        rows = sweep.run_sweep(spec, args.out, force=args.force, workers=args.workers,
                               client=client, progress=not args.quiet,
                               on_error=lambda m: print(f"jamjax: warning: {m}", file=sys.stderr))
    except OSError as err:
        return _refused(err, args.out)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    ok = sum(1 for r in rows if r.get("converged"))
    print(f"{args.out}: {ok}/{len(rows)} packings converged; table in {args.out / 'results.csv'}")
    return 0 if ok == len(rows) else 1


def run(argv: list[str] | None = None) -> None:
    """The ``jamjax`` command: ``main``, then exit with its status. ``jamjax jam`` (one
    packing, then the process ends) runs with the cyclic garbage collector off: its full passes
    over the objects that loading numba or JAX makes are ~0.06 s of a ~0.6 s start-up
    (docs/performance.md §1), and a jam makes almost no cyclic garbage (~2 000 objects in a
    20 000-step run on the jax engine). Before the exit, every object is moved out of the
    collector's reach (``gc.freeze``): the interpreter's last collection then skips them, ~0.2 s
    of a run's teardown (JAX, XLA, numba)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["jam"]:
        gc.disable()
    code = main(argv)
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":
    run()
