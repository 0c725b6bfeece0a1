"""Where a FIRE step's time goes: the minimiser's compiled loop against its pieces.

    python benchmarks/step_profile.py [--n 2000] [--baseline 3041875] [--rounds 3] [--repeats 2]
                                      [--head-only]

A steady-state profile (no list rebuilds): the bidisperse preset at fixed volume φ = 0.66 is
relaxed for 6 000 FIRE steps from its seed-0 random start, then each variant below runs 2 000
more steps from that state, ``--rounds`` times interleaved in a process, in ``--repeats``
processes per package tree taking turns (median of all rounds), pinned to one core (core 0, or ``STEP_PROFILE_CORE``). Compile is excluded (every timed call is preceded by an identical one).

Variants, per package tree (HEAD and the ``--baseline`` commit, extracted with ``git archive``):
  * ``runner α=1``, ``runner α=1.5``: ``Problem.make_runner()`` — the loop jam/relax run, one
    replica (batch of one);
  * ``runner B=4 α=1, vmap`` / ``map``: four copies of the replica in one batch, vmapped or
    (HEAD's CPU default, ``Problem.batching``) stepped one after another inside the compiled
    loop (time per replica-step);
HEAD's runners once more with the JAX pair kernel (``JAMJAX_PAIR_KERNEL=jax``; HEAD runs the
numba custom call of ``jamjax/_pairkernel.py`` for float64 on CPU), and, HEAD only, the pair kernel
alone (``forces_and_virial`` in a ``fori_loop``, positions moved a little each step so nothing is
hoisted) with α a compile-time constant 1, α traced (XLA:CPU's ``pow``), α traced through the
runner's fast path (``unit_alpha``), and the numba kernel.

Prints a table (ms per step) and writes benchmarks/results/step_profile.json and
docs/figures/step_profile.png.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "step_profile.json"
FIGURE = ROOT / "docs" / "figures" / "step_profile.png"

WORKER = r"""
import dataclasses, json, sys, time
import numpy as np
import jamjax
import jax, jax.numpy as jnp
from jamjax._jam import _setup, _problem, _dt_max
from jamjax._minimize import Params
from jamjax import _energy

n, rounds, kernels, first_only = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "1", sys.argv[4] == "1"
K = 2000
sc = jamjax.Scene.preset("bidisperse").updated({"particles.n": n, "state.volume_fraction": 0.66})
st = _setup(sc, 0)
prob = _problem(sc, st)
search = prob.search
radii = jnp.asarray(st.radii)


def batch(B, alpha, mode=None):
    s = jnp.broadcast_to(jnp.asarray(st.s0), (B,) + st.s0.shape)
    box = jnp.broadcast_to(jnp.asarray(st.box0), (B, st.s0.shape[1]))
    params = Params(jnp.zeros(B), jnp.full(B, alpha), jnp.full(B, 1e-30),
                    jnp.full(B, _dt_max(alpha, 0.01)), jnp.full(B, 10**8, jnp.int32), radii,
                    jnp.zeros(B), jnp.ones(B))
    init = jax.jit(jax.vmap(prob.init_replica, in_axes=(0, 0, Params(0, 0, 0, 0, 0, None, 0, 0))))
    reps = init(s, box, params)
    pl, _ = search.allocate(s, box, radii, slack=1.3)
    p = dataclasses.replace(prob, batching=mode) if mode else prob
    run, state_of = p.make_runner(), jax.jit(jax.vmap(p.state_of))
    while True:
        reps2, pl2 = run(reps, pl, params, 1000 if int(reps.fire.step[0]) < 6000 else K)
        if int(reps.fire.step[0]) >= 6000 and int(reps2.fire.step[0] - reps.fire.step[0]) == K:
            return reps, pl, params, run      # K steps from here need no list rebuild
        reps, pl = reps2, pl2
        if bool(jnp.any(pl.error != 0)):
            sa, ba = state_of(reps)
            pl = search.rebuild_lists(sa, ba, radii, pl)


def timed(f):
    jax.block_until_ready(f())
    t0 = time.perf_counter()
    jax.block_until_ready(f())
    return time.perf_counter() - t0


cases = {}
variants = [("runner α=1", 1, 1.0, None), ("runner α=1.5", 1, 1.5, None),
            ("runner B=4 α=1, vmap", 4, 1.0, None)]
if hasattr(prob, "batching"):    # HEAD: the batch stepped vmapped or one replica after another
    variants[-1] = variants[-1][:3] + ("vmap",)
    variants.append(("runner B=4 α=1, map", 4, 1.0, "map"))
if first_only:
    variants = variants[:1]
for name, B, alpha, mode in variants:
    reps, pl, params, run = batch(B, alpha, mode)
    cases[name] = (lambda reps=reps, pl=pl, params=params, run=run: run(reps, pl, params, K), K * B)

if kernels:
    reps, pl, params, _ = batch(1, 1.0)
    s0 = jax.vmap(prob.state_of)(reps)[0][0]
    b0 = reps.box_ref[0]
    idx = pl.idx[0]

    def kernel_loop(alpha_const, fast):
        @jax.jit
        def f(s, alpha):
            a = 1.0 if alpha_const else alpha
            unit = (alpha == 1.0) if fast else None
            def body(k, s):
                r = _energy.forces_and_virial(s, b0, radii, a, idx, unit)
                return s + 1e-9 * r.force
            return jax.lax.fori_loop(0, K, body, s)
        return lambda: f(s0, 1.0)
    cases["kernel, α constant"] = (kernel_loop(True, False), K)
    cases["kernel, α traced (pow)"] = (kernel_loop(False, False), K)
    cases["kernel, α traced, fast path"] = (kernel_loop(False, True), K)
    from jamjax import _pairkernel

    @jax.jit
    def numba_loop(s, alpha):
        def body(k, s):
            return s + 1e-9 * _pairkernel.forces_and_virial(s, b0, radii, alpha, idx).force
        return jax.lax.fori_loop(0, K, body, s)
    cases["kernel, numba (α traced)"] = (lambda: numba_loop(s0, 1.0), K)

out = {k: [] for k in cases}
for _ in range(rounds):
    for k, (f, work) in cases.items():
        out[k].append(1e3 * timed(f) / work)
print(json.dumps({"file": jamjax.__file__, "ms_per_step": out}))
"""


def _tree(commit: str, dest: Path) -> Path:
    tar = dest / "src.tar"
    subprocess.run(["git", "archive", "--format=tar", "-o", str(tar), commit, "jamjax"], cwd=ROOT,
                   check=True)
    with tarfile.open(tar) as t:
        t.extractall(dest, filter="data")
    return dest


def _worker(tree: Path, n: int, rounds: int, kernels: bool, first_only: bool = False,
            **env_extra) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), JAX_PLATFORMS="cpu", **env_extra)
    cmd = [sys.executable, "-c", WORKER, str(n), str(rounds), "1" if kernels else "0",
           "1" if first_only else "0"]
    if hasattr(os, "sched_getaffinity") and len(os.sched_getaffinity(0)) > 1:
        cmd = ["taskset", "-c", os.environ.get("STEP_PROFILE_CORE", "0")] + cmd
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=tempfile.gettempdir())
    if out.returncode:
        raise RuntimeError(out.stderr[-3000:])
    data = json.loads(out.stdout.strip().splitlines()[-1])
    if not data["file"].startswith(str(tree)):
        raise RuntimeError(f"worker imported {data['file']}, not the tree {tree}")
    return data["ms_per_step"]


def plot(res: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [(f"{tree}: {k}", statistics.median(v)) for tree, d in res["trees"].items()
            for k, v in d.items()]
    fig, ax = plt.subplots(figsize=(7.5, 0.45 * len(rows) + 1.2))
    ax.barh(range(len(rows)), [v for _, v in rows], color="tab:blue")
    ax.set_yticks(range(len(rows)), [k for k, _ in rows])
    ax.invert_yaxis()
    ax.set_xlabel("ms per droplet-replica step (median)")
    ax.set_title(f"FIRE step, bidisperse N = {res['n']}, φ = 0.66, one core")
    for y, (_, v) in enumerate(rows):
        ax.text(v, y, f" {v:.3f}", va="center")
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=150)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--baseline", default="3041875")
    ap.add_argument("--rounds", type=int, default=3, help="timed rounds per worker process")
    ap.add_argument("--repeats", type=int, default=2, help="worker processes per tree, in turns")
    ap.add_argument("--head-only", action="store_true", help="HEAD only; print, write nothing")
    args = ap.parse_args(argv)
    if args.head_only:
        for k, v in _worker(ROOT, args.n, args.rounds, False).items():
            print(f"HEAD {k:30s} {statistics.median(v):8.4f} ms/step  " + " ".join(f"{x:.4f}" for x in v))
        return 0
    res = {"n": args.n, "baseline": args.baseline, "rounds": args.rounds, "repeats": args.repeats,
           "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.system()}",
           "trees": {}}

    def add(tree: str, out: dict) -> None:
        for k, v in out.items():
            res["trees"].setdefault(tree, {}).setdefault(k, []).extend(v)

    with tempfile.TemporaryDirectory() as tmp:
        base = _tree(args.baseline, Path(tmp))
        # the trees take turns, ``--repeats`` times: a shared machine's slow spells then fall
        # on all of them
        for _ in range(args.repeats):
            add(f"baseline {args.baseline}", _worker(base, args.n, args.rounds, False))
            add("HEAD", _worker(ROOT, args.n, args.rounds, True))
            # HEAD's runner with the JAX pair kernel instead of the numba custom call
            # (jamjax/_pairkernel.py; the choice for CPU float64 runs since stop 13)
            add("HEAD, JAX kernel", _worker(ROOT, args.n, args.rounds, False,
                                            JAMJAX_PAIR_KERNEL="jax"))
    print(f"{'tree':18s} {'variant':30s} {'ms/step (median)':>16s}  all rounds")
    for tree, d in res["trees"].items():
        for k, v in d.items():
            print(f"{tree:18s} {k:30s} {statistics.median(v):16.4f}  "
                  + " ".join(f"{x:.4f}" for x in v))
    base = res["trees"][f"baseline {args.baseline}"]
    head = res["trees"]["HEAD"]
    res["speedup"] = {k: statistics.median(base[k]) / statistics.median(head[k]) for k in base}
    res["speedup"]["B=4: baseline vmap / HEAD map"] = (statistics.median(base["runner B=4 α=1, vmap"])
                                                       / statistics.median(head["runner B=4 α=1, map"]))
    for k, v in res["speedup"].items():
        print(f"baseline / HEAD, {k}: {v:.2f}x")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(res, indent=1))
    plot(res)
    print(f"wrote {RESULTS.relative_to(ROOT)} and {FIGURE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
