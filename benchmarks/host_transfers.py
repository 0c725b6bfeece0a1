"""Host round trips of the jax engine: none per FIRE step, one per chunk of steps.

Without a GPU to time, this shows what would make the jax backend slow on one:
a host round trip per step. The engine steps FIRE inside one compiled ``lax.while_loop`` (list
checks, rebuilds and the convergence test on the device) and returns to Python only between
chunks (500 … 50 000 steps, about a second of work each) for the progress bar and the stage
logic. This script jams a packing on the jax backend and counts

* the calls of the compiled runner (each one dispatch and, after it, one device → host read of
  the step count and the list-overflow flag),
* the engine's reports (the residuals read to the host after each chunk),
* host-interaction operations in the compiled runner's optimised HLO (outfeed, infeed, send,
  recv, host callbacks): 0 means nothing inside the loop goes to the host,

and runs one chunk under ``jax.transfer_guard("disallow")`` (no implicit transfer either way;
the chunk length is put on the device explicitly first).
The counting wraps the engine's methods from outside (this script only).

    python benchmarks/host_transfers.py [--n 2000] [--pressure 10]

Writes benchmarks/results/<machine>/host_transfers.json.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path

from machine import describe, results_file, results_option, results_path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = results_path("host_transfers.json")     # main() sets it from --results
HOST_OPS = re.compile(r"\b(outfeed|infeed|send|recv|send-done|recv-done)\(|"
                      r"custom_call_target=\"[^\"]*(callback|host)[^\"]*\"", re.I)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--pressure", type=float, default=10.0)
    results_option(ap, "host_transfers.json")
    args = ap.parse_args()
    global RESULTS
    RESULTS = results_file(args, "host_transfers.json", read=False)
    import jax

    import jamjax
    from jamjax.backends import jax as jax_backend

    calls = {"runner": 0, "report": 0, "steps_in_runner": 0, "hlo_host_ops": None,
             "guarded_chunk": None}
    engine_cls = jax_backend.JaxEngine
    run_of, report_of = engine_cls._run, engine_cls.report

    def counted_run(self):
        fn = run_of(self)

        def wrapped(reps, pl, params, n):
            if calls["hlo_host_ops"] is None:
                hlo = fn.lower(reps, pl, params, n).compile().as_text()
                calls["hlo_host_ops"] = len(HOST_OPS.findall(hlo))
                calls["hlo_chars"] = len(hlo)
            if calls["guarded_chunk"] is None and int(n) > 0:
                n_dev = jax.device_put(n)      # the chunk length: the dispatch's one input
                with jax.transfer_guard("disallow"):
                    out = fn(reps, pl, params, n_dev)
                    jax.block_until_ready(out)
                calls["guarded_chunk"] = "ran with jax.transfer_guard('disallow')"
            else:
                out = fn(reps, pl, params, n)
            calls["runner"] += 1
            calls["steps_in_runner"] += int(out[2])
            return out
        return wrapped

    def counted_report(self, state):
        calls["report"] += 1
        return report_of(self, state)

    engine_cls._run = counted_run
    engine_cls.report = counted_report
    scene = jamjax.Scene.preset("bidisperse").updated({
        "particles.n": args.n, "state.pressure_Pa": args.pressure, "run.backend": "jax"})
    t = time.perf_counter()
    p = jamjax.jam(scene, progress=False)
    wall = time.perf_counter() - t
    data = {"machine": describe(), "device": jax.default_backend(), "n": args.n,
            "pressure_Pa": args.pressure, "converged": p.converged, "steps": p.steps,
            "wall_s": wall, **calls,
            "steps_per_round_trip": p.steps / max(calls["runner"], 1)}
    RESULTS.write_text(json.dumps(data, indent=1) + "\n")
    print(f"# machine: {data['machine']} (jax on {data['device']})")
    print(f"bidisperse N = {args.n}, {args.pressure:g} Pa, backend jax: {p.steps} steps "
          f"({'converged' if p.converged else p.status}), {wall:.1f} s")
    print(f"compiled runner calls: {calls['runner']} (one device->host read each); reports: "
          f"{calls['report']}; steps per host round trip: {data['steps_per_round_trip']:.0f}")
    print(f"host-interaction ops in the runner's optimised HLO: {calls['hlo_host_ops']} "
          f"(of {calls['hlo_chars']:,} characters); one chunk {calls['guarded_chunk']}")


if __name__ == "__main__":
    main()
