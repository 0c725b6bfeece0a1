"""What the benchmarks say about the machine they ran on, and where their results go (imported by
the scripts beside it, and by those in studies/, which put benchmarks/ on sys.path)."""

from __future__ import annotations

import os
import platform
import re
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
FIGURES = Path(__file__).resolve().parents[1] / "docs" / "figures"


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (else what ``platform`` says)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_slug(model: str | None = None) -> str:
    """The machine's folder under benchmarks/results/: the CPU's vendor and family from its model
    name, lower case ("AMD EPYC 7763 64-Core Processor" -> "amd-epyc", "Intel(R) Xeon(R)
    Processor" -> "intel-xeon")."""
    name = re.sub(r"\((r|tm)\)", " ", (model or cpu_model()).lower())
    words = [w for w in re.split(r"[^a-z0-9]+", name) if w and w not in {"cpu", "processor"}]
    return "-".join(words[:2]) or "unknown"


def results_path(name: str, machine: str | None = None) -> Path:
    """benchmarks/results/<machine>/<name>: where a script writes its results on this machine (or
    reads another machine's with ``machine``, a slug such as "intel-xeon"); every script's default
    ``--results`` comes from here."""
    return RESULTS / (machine or machine_slug()) / name


def kept_results(name: str) -> Path:
    """The kept ``name`` to read: this machine's if there is one, else the one other machine's
    (benchmarks/results/*/<name>); this machine's path when there is none."""
    here = results_path(name)
    found = sorted(RESULTS.glob(f"*/{name}"))
    return here if here.exists() or not found else found[0]


def results_option(ap, name: str) -> None:
    """``--results PATH``: the JSON a script writes (default: ``results_path(name)``, this
    machine's) and reads with ``--replot`` or ``--table`` (default: ``kept_results(name)``)."""
    ap.add_argument("--results", type=Path, default=None,
                    help=f"the results JSON (default: benchmarks/results/<machine>/{name}, the machine "
                         "this runs on; to redraw or tabulate: the kept one, this machine's or another's)")


def results_file(args, name: str, read: bool = False) -> Path:
    """The path ``results_option`` chose: ``--results``, else this machine's file to write (its
    folder made), or the kept one to read (``read``)."""
    path = args.results or (kept_results(name) if read else results_path(name))
    if not read:
        path.parent.mkdir(parents=True, exist_ok=True)
    return path


def describe(how: str = "") -> str:
    """"x86_64, <model>, 2 CPUs" (+ ``how`` the script ran, e.g. "one process")."""
    text = f"{platform.machine()}, {cpu_model()}, {os.cpu_count()} CPUs"
    return f"{text}{', ' + how if how else ''}"


def compile_bytecode(tree: Path | None = None) -> None:
    """Byte-compile the jamjax modules of source ``tree`` (default: this checkout) into
    ``__pycache__`` before a process is timed, as a first import or a non-editable install
    leaves them: where ``PYTHONDONTWRITEBYTECODE`` is set (these VMs), an editable checkout is
    otherwise compiled from source in every process (~0.05 s)."""
    import compileall

    root = Path(__file__).resolve().parents[1] if tree is None else Path(tree)
    compileall.compile_dir(str(root / "jamjax"), quiet=1)


def pin_to_core(core: int = 0) -> None:
    """Run this process on the ``core``-th of the cores it may use (one XLA thread when done
    before JAX starts). Benchmark scripts only: jamjax itself never pins."""
    if hasattr(os, "sched_setaffinity"):
        allowed = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {allowed[core % len(allowed)]})


def save_figure(fig, path: Path, title: str) -> None:
    """Title (the machine), tight layout, write ``path`` at 150 dpi (its folder made)."""
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150)
    print(f"wrote {path}")


def power_exponent(x, y) -> float:
    """The exponent b of y ∝ x^b, least squares in log-log (nan with fewer than two x)."""
    import numpy as np
    x, y = np.asarray(x, float), np.asarray(y, float)
    return float(np.polyfit(np.log(x), np.log(y), 1)[0]) if len(set(x)) > 1 else float("nan")


def n_ticks(axes, ns, legend_size: float = 8) -> None:
    """Log-N axes labelled at the measured sizes (2,000 4,000 …) instead of matplotlib's
    overlapping minor labels, and their legends."""
    ticks = sorted(set(ns))
    labels, last = [], None
    for t in ticks:             # a size within 1.4x of the last labelled one: a tick, no label
        crowded = last is not None and t < 1.4 * last
        labels.append("" if crowded else f"{t:,}")
        last = last if crowded else t
    for ax in axes:
        ax.set_xticks(ticks, labels, minor=False)
        ax.set_xticks([], minor=True)
        ax.legend(fontsize=legend_size)


def merge_row(path: Path, row: dict, key) -> list:
    """Put ``row`` into the JSON results file ``path`` ({"runs": [...]}), replacing the row with
    the same ``key(row)``, re-reading the file first (two runs, one per core, may share it);
    returns the rows."""
    import json
    rows = json.loads(path.read_text())["runs"] if path.exists() else []
    rows = [r for r in rows if key(r) != key(row)] + [row]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(dict(runs=rows), indent=1))
    return rows


def load_rows(path: Path) -> list:
    """The rows of a results file ({"runs": [...]}), or none where it does not exist yet."""
    import json
    return json.loads(path.read_text())["runs"] if path.exists() else []


def save_rows(path: Path, rows: list, how: str = "one process") -> None:
    """Write ``rows`` as {"machine": describe(how), "runs": rows}, atomically (a killed run keeps
    the rows of its last save and resumes from them)."""
    import json
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"machine": describe(how), "runs": rows}, indent=0))
    tmp.replace(path)


def rows_main(ap, name: str, run, *reports, argv=None) -> None:
    """A resumable study's command line: ``--results`` and ``--replot`` added to ``ap``;
    ``run(args)`` unless --replot, then each of ``reports`` (its table, its figure) on the rows
    of the kept results."""
    results_option(ap, name)
    ap.add_argument("--replot", action="store_true", help="redraw and tabulate the kept results")
    args = ap.parse_args(argv)
    if not args.replot:
        run(args)
    rows = load_rows(results_file(args, name, read=True))
    for report in reports:
        report(rows)
