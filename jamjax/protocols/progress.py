"""A progress line for minimisations that run longer than a few seconds (tqdm, on stderr).

The bar counts decades of the worst replica's residual, from where the stage started down to
the tolerance, so it moves at the pace convergence actually makes.
"""

from __future__ import annotations

import math
import sys

import numpy as np

__all__ = ["Progress"]

DELAY_S = 3.0


class Progress:
    def __init__(self, label: str, n_stages: int, tol: float, *, enabled: bool | None = None):
        self.label = label
        self.n_stages = n_stages
        self.tol = tol
        self.enabled = enabled is not False  # tqdm itself waits DELAY_S before drawing
        self.bar = None
        self.stage = 0
        self.start = None

    def start_stage(self, k: int, p_hat: float):
        self.stage = k
        self.p_hat = p_hat
        self.start = None
        if self.bar is not None:
            self.bar.reset()

    def _bar(self):
        if self.bar is None and self.enabled:
            from tqdm.auto import tqdm
            self.bar = tqdm(total=1.0, delay=DELAY_S, file=sys.stderr, leave=False,
                            bar_format="{desc} |{bar}| {elapsed}{postfix}", dynamic_ncols=True)
        return self.bar

    def update(self, steps, res_f, res_p, status):
        running = status == 0
        worst = np.where(running, np.maximum(res_f, res_p), 0.0)
        w = float(np.max(worst)) if np.any(running) else self.tol
        if not math.isfinite(w):
            w = 1e300
        if self.start is None:
            self.start = max(w, self.tol * 10)
        bar = self._bar()
        if bar is None:
            return
        decades = math.log10(self.start / self.tol)
        done = min(1.0, max(0.0, math.log10(self.start / max(w, self.tol)) / decades))
        bar.desc = f"{self.label} stage {self.stage + 1}/{self.n_stages} p̂={self.p_hat:.1e}"
        bar.set_postfix_str(f"steps {int(np.max(steps)):,} residual {w:.1e} "
                            f"({int(np.sum(~running))}/{running.size} done)", refresh=False)
        bar.n = done
        bar.refresh()

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None
