"""Sweeps: a grid of scene keys × seeds, run as ensembles, resumable, local or on Dask.

A sweep file::

    scene = "bidisperse"            # preset name, or a scene file (relative to the sweep file)
    seeds = 4                       # replicas per grid point (seeds run.seed, run.seed + 1, ...)
    batch_size = 16                 # most replicas in one ensemble (optional)
    [grid]                          # Cartesian product, in file order
    "state.pressure_Pa" = [1.0, 10.0, 100.0, 1000.0]
    "particles.n" = [2000]
    [set]                           # fixed overrides (optional)
    "run.tolerance" = 1e-8

Layout of the results directory::

    DIR/sweep.json                  the resolved sweep (a restart must match it)
    DIR/points/p000-<keys>/         one per point: point.json (pooled P(f) fit, means) and
        seed-0/ ...                 per replica the files of ``jamjax jam``
    DIR/results.csv                 one row per replica

Replicas of points that share the static structure (``jamjax.protocols.ensemble.static_key``:
N, dimension, box, pair method, precision, protocol, backend) are minimised as one ensemble
(each with its own protocol, ``jamjax.ensemble``). The grouping into
batches depends only on the sweep file, and a batch with any point missing is rerun whole, so a
restarted sweep computes exactly what an uninterrupted one would (bit for bit on one machine).
Every directory is assembled under a temporary name and renamed: a kill at any moment leaves
finished points complete and nothing half-written. CSV rather than Parquet: one small table,
readable by anything, and no extra dependency (pyarrow is ~100 MB).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import json
import math
import re
import shutil
import tomllib
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..io import plots, write_results
from ..io.files import ResultsExist, atomic_directory, atomic_write, to_json
from ..scene import Scene, SceneError, load_scene
from ..protocols.ensemble import Ensemble, ensemble, static_key

__all__ = ["SweepSpec", "load_sweep", "run_sweep", "ROW_KEYS", "MECHANICS_KEYS"]

ROW_KEYS = ("point", "seed", "converged", "status", "phi", "Z", "Z_no_rattlers", "n_rattlers",
            "pressure_Pa", "pressure_target_Pa", "fit_n", "fit_n_err", "steps", "wall_s")
MECHANICS_KEYS = ("bulk_modulus_Pa", "shear_modulus_Pa", "n_zero_modes")  # output.mechanics
_TOP_KEYS = {"scene", "seeds", "grid", "set", "batch_size"}


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: base scene, grid, fixed overrides, seeds per point."""

    scene: str
    seeds: int
    grid: tuple[tuple[str, tuple], ...]
    fixed: tuple[tuple[str, Any], ...] = ()
    batch_size: int = 16
    base_dir: str = "."

    def to_dict(self) -> dict:
        return {"scene": self.scene, "seeds": self.seeds, "batch_size": self.batch_size,
                "grid": {k: list(v) for k, v in self.grid}, "set": dict(self.fixed)}

    def points(self) -> list[dict[str, Any]]:
        """The grid points, each as ``{dotted key: value}``, in file order."""
        keys = [k for k, _ in self.grid]
        return [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in self.grid))]

    def seeds_of(self, point: dict[str, Any]) -> list[int]:
        """The seeds of a point's replicas: run.seed, run.seed + 1, ..."""
        base = self.scene_of(point).run.seed
        return [base + r for r in range(self.seeds)]

    def scene_of(self, point: dict[str, Any]) -> Scene:
        spec = self.scene
        path = Path(self.base_dir) / spec
        base = load_scene(str(path) if path.is_file() else spec)  # a preset name, or an error
        return base.updated({**dict(self.fixed), **point})


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file; every point's scene is built (and so checked) here."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise SceneError(f"{path}: no such sweep file") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, ValueError, RecursionError) as err:
        raise SceneError(f"{path}: not a TOML sweep file ({str(err).splitlines()[0]})") from None
    except OSError as err:
        raise SceneError(f"{path}: cannot read ({err.strerror})") from None
    for key in data:
        if key not in _TOP_KEYS:
            raise SceneError(f"sweep.{key}: unknown key; allowed: {', '.join(sorted(_TOP_KEYS))}")
    scene = data.get("scene")
    if not isinstance(scene, str) or not scene:
        raise SceneError(f"sweep.scene = {scene!r}: expected a preset name or a scene file path")
    seeds = data.get("seeds", 1)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= 100_000:
        raise SceneError(f"sweep.seeds = {seeds!r}: expected an integer number of replicas >= 1")
    batch = data.get("batch_size", 16)
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise SceneError(f"sweep.batch_size = {batch!r}: expected an integer >= 1")
    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        raise SceneError(f"sweep.grid = {grid!r}: expected a table of \"section.key\" = [values]")
    items = []
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise SceneError(f"sweep.grid.{key} = {values!r}: expected a non-empty list of values")
        items.append((key, tuple(values)))
    fixed = data.get("set", {})
    if not isinstance(fixed, dict):
        raise SceneError(f"sweep.set = {fixed!r}: expected a table of \"section.key\" = value")
    spec = SweepSpec(scene, seeds, tuple(items), tuple(fixed.items()), batch, str(path.parent))
    for point in spec.points():
        try:
            if spec.scene_of(point).column:
                raise SceneError("state.body_force_g: a column is jammed one at a time with "
                                 "`jamjax jam` (sweeps batch replicas; columns are not supported)")
        except SceneError as err:
            where = ", ".join(f"{k}={v!r}" for k, v in point.items())
            raise SceneError(f"sweep point {{{where}}}: {err}") from None
    return spec


# --------------------------------------------------------------------------- planning


def point_id(k: int, point: dict[str, Any]) -> str:
    """A readable directory name: p003-pressure_Pa=100-n=2000."""
    parts = [f"{key.split('.')[-1]}={value}" for key, value in point.items()]
    slug = re.sub(r"[^A-Za-z0-9_.=+-]", "_", "-".join(parts))[:80]
    return f"p{k:03d}" + (f"-{slug}" if slug else "")


def plan(spec: SweepSpec) -> list[list[int]]:
    """Batches of point indices: points sharing a static structure, at most batch_size replicas
    each (a point's seeds are never split). Depends only on the sweep."""
    groups: dict[tuple, list[int]] = {}
    for k, point in enumerate(spec.points()):
        groups.setdefault(static_key(spec.scene_of(point)), []).append(k)
    per_batch = max(1, spec.batch_size // spec.seeds)
    return [idx[i:i + per_batch] for idx in groups.values() for i in range(0, len(idx), per_batch)]


# --------------------------------------------------------------------------- running


def run_batch(spec_dict: dict, base_dir: str, point_indices: list[int], out: str,
              progress: bool = False) -> list[str]:
    """Minimise the replicas of some points as one ensemble and write the missing point
    directories. Returns the ids written. Runs in the caller's process or on a worker."""
    spec = _spec_from_dict(spec_dict, base_dir)
    points = spec.points()
    jobs = [(k, spec.scene_of(points[k]).updated({"run.seed": seed}), seed)
            for k in point_indices for seed in spec.seeds_of(points[k])]
    ens = ensemble([sc for _, sc, _ in jobs], [seed for _, _, seed in jobs],
                   progress=progress)
    written = []
    root = Path(out) / "points"
    for k in point_indices:
        pid = point_id(k, points[k])
        if (root / pid).exists():
            continue  # finished by an earlier, interrupted run of this same batch
        members = [b for b, job in enumerate(jobs) if job[0] == k]
        with atomic_directory(root / pid) as tmp:
            summaries = []
            for b in members:
                d = tmp / f"seed-{jobs[b][2]}"
                d.mkdir()
                summaries.append(write_results(ens[b], d, extra={
                    "point": pid, "point_keys": points[k], "batch_size": len(jobs)}))
            _write_point(tmp, pid, points[k], [ens[b] for b in members], summaries,
                         jobs[members[0]][1])
        written.append(pid)
    return written


def _write_point(tmp: Path, pid: str, point: dict, packings, summaries, scene: Scene) -> None:
    ens = Ensemble(tuple(packings), 0.0)
    fit = ens.fit_force_distribution()
    stats = {}
    for key in ("phi", "Z_no_rattlers", "Z", "fit_n", "pressure_Pa", "rattler_fraction"):
        vals = np.array([s[key] for s in summaries if s.get(key) is not None], float)
        stats[key] = {"mean": float(vals.mean()) if vals.size else None,
                      "sd": float(vals.std(ddof=1)) if vals.size > 1 else None}
    data = {"point": pid, "keys": point, "seeds": [p.seed for p in packings],
            "converged": [p.converged for p in packings], "pooled_fit_n": fit.n,
            "pooled_fit_n_err": fit.n_err, "pooled_forces": fit.n_samples, **stats}
    with atomic_write(tmp / "point.json", "w") as fh:
        json.dump(to_json(data), fh, indent=2)
    if scene.output.plots and all(p.contacts.n for p in packings):
        plots.plot_pooled_force_distribution(ens, tmp / "pf.png", title=pid)


def _spec_from_dict(d: dict, base_dir: str) -> SweepSpec:
    return SweepSpec(d["scene"], d["seeds"], tuple((k, tuple(v)) for k, v in d["grid"].items()),
                     tuple(d["set"].items()), d["batch_size"], base_dir)


def run_sweep(spec: SweepSpec, out: str | Path, *, force: bool = False, workers: int = 1,
              client=None, progress: bool = True, on_error: Callable[[str], None] | None = None
              ) -> list[dict]:
    """Run the missing points of ``spec`` into ``out``; returns the rows of results.csv.

    ``workers`` > 1 runs batches in that many local processes (one core each); ``client`` is a
    ``dask.distributed.Client`` to submit batches to instead (workers must see ``out``).
    """
    out = Path(out)
    _prepare(out, spec, force)
    batches = plan(spec)
    points = spec.points()
    todo = [b for b in batches
            if any(not (out / "points" / point_id(k, points[k])).exists() for k in b)]
    total = sum(len(b) for b in batches) * spec.seeds
    done = total - sum(len(b) for b in todo) * spec.seeds
    spec_dict = spec.to_dict()
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=total, initial=done, unit="packing", desc="sweep", dynamic_ncols=True)
    failures = []

    def finished(batch, exc):
        if exc is not None:
            ids = ", ".join(point_id(k, points[k]) for k in batch)
            msg = f"batch {ids} failed: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            failures.append(msg)
            if on_error:
                on_error(msg)
        if bar is not None:
            bar.update(len(batch) * spec.seeds)

    try:
        if client is not None:
            from distributed import as_completed
            futures = {client.submit(run_batch, spec_dict, spec.base_dir, b, str(out), pure=False): b
                       for b in todo}
            for fut in as_completed(futures):
                finished(futures[fut], fut.exception())
        elif workers > 1 and len(todo) > 1:
            import concurrent.futures as cf
            import multiprocessing as mp
            ctx = mp.get_context("spawn")
            with cf.ProcessPoolExecutor(workers, mp_context=ctx) as pool:
                futures = {pool.submit(run_batch, spec_dict, spec.base_dir, b, str(out)): b for b in todo}
                for fut in cf.as_completed(futures):
                    finished(futures[fut], fut.exception())
        else:
            for b in todo:
                try:
                    run_batch(spec_dict, spec.base_dir, b, str(out), progress=progress)
                    finished(b, None)
                except Exception as exc:  # a failed batch is recorded and the sweep goes on
                    finished(b, exc)
    finally:
        if bar is not None:
            bar.close()
    rows = collect_rows(out, spec)
    _write_csv(out / "results.csv", rows, [k for k, _ in spec.grid])
    if failures:
        with atomic_write(out / "failures.txt", "w") as fh:
            fh.write("\n".join(failures) + "\n")
    return rows


def _prepare(out: Path, spec: SweepSpec, force: bool) -> None:
    want = to_json(spec.to_dict())
    marker = out / "sweep.json"
    if out.exists() and not out.is_dir():
        raise ResultsExist(f"{out}: exists and is not a directory")
    if marker.exists():
        try:
            have = json.loads(marker.read_text())
        except ValueError:
            have = None
        if have != want:
            if not force:
                raise ResultsExist(f"{out}: holds a different sweep; use --force to replace it")
            shutil.rmtree(out)
    elif out.is_dir() and any(out.iterdir()) and not force:
        raise ResultsExist(f"{out}: exists and is not a jamjax sweep; use --force to replace it")
    (out / "points").mkdir(parents=True, exist_ok=True)
    for stale in (out / "points").glob(".*.tmp"):  # left by a killed run
        shutil.rmtree(stale, ignore_errors=True)
    with atomic_write(marker, "w") as fh:
        json.dump(want, fh, indent=2)


def collect_rows(out: Path, spec: SweepSpec) -> list[dict]:
    """One row per replica of every finished point, in grid order; unfinished points give
    rows with status 'missing'."""
    rows = []
    for k, point in enumerate(spec.points()):
        pid = point_id(k, point)
        d = out / "points" / pid
        seeds = spec.seeds_of(point)
        for seed in seeds:
            try:
                s = json.loads((d / f"seed-{seed}" / "summary.json").read_text())
            except (OSError, ValueError):
                s = {"converged": False, "status": "missing (not run, or its batch failed)"}
            row = {"point": pid, **point, "seed": seed}
            row.update({key: s.get(key) for key in ROW_KEYS if key not in ("point", "seed")})
            row.update({key: s[key] for key in MECHANICS_KEYS if key in s})
            rows.append(row)
    return rows


def _write_csv(path: Path, rows: list[dict], grid_keys: list[str]) -> None:
    columns = ["point", *grid_keys, *[k for k in ROW_KEYS if k != "point"]]
    columns += [k for k in MECHANICS_KEYS if any(k in r for r in rows)]   # output.mechanics
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None or (isinstance(r.get(k), float) and not math.isfinite(r[k]))
                        else r.get(k)) for k in columns})
    with atomic_write(path, "w") as fh:
        fh.write(buf.getvalue())
