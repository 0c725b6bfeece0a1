"""The interface a minimisation stage needs from an engine, and what it reports back.

An engine minimises a batch of B replicas of one :class:`jamjax.minimize.Problem`, each with its
own :class:`jamjax.minimize.Params`; it owns everything in between (coordinates, FIRE's state,
pair lists and their rebuilds). The stage loop (``jamjax.protocols.driver``) drives it:

    state = engine.start(s, box, radii, params)   # replicas at rest, forces evaluated
    state = engine.run(state, n_steps)            # up to n_steps more FIRE steps each
    engine.report(state)                          # steps, status, residuals (NumPy)
    state = engine.stop(state, mask, status)      # stop replicas (stalled, failed earlier)
    s, box = engine.positions(state)              # fractional positions, boxes (NumPy)
    state = engine.restage(state, params)         # the next stage, warm-started, same lists

Every array that crosses the interface is NumPy on the host (an engine may keep its state on a
device); each replica's trajectory depends only on its own parameters, not on its batch.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np

from ..minimize.problem import Params, Problem

__all__ = ["Engine", "Report"]


class Report(NamedTuple):
    """Where each replica of a batch stands (NumPy, (B,) unless said)."""

    steps: np.ndarray        # steps taken in this stage
    status: np.ndarray       # jamjax.minimize.Status
    res_f: np.ndarray        # force residual max|F|/⟨f⟩
    res_p: np.ndarray        # pressure residual |P/Π − 1| (0 at fixed volume)
    mean_force: np.ndarray   # ⟨f⟩ (σ⟨R⟩)
    max_force: np.ndarray    # max|F| (σ⟨R⟩)
    energy: np.ndarray       # U (σ⟨R⟩²)
    box: np.ndarray          # (B, d)


class Engine(Protocol):
    """What ``jamjax.protocols.driver`` calls; ``name`` is what summary.json reports."""

    name: str
    problem: Problem

    def start(self, s: np.ndarray, box: np.ndarray, radii: np.ndarray, params: Params) -> Any:
        """Replicas at rest at fractional positions ``s`` (B, N, d) in boxes ``box`` (B, d);
        ``radii`` (), (N,) or (B, N)."""

    def restage(self, state: Any, params: Params) -> Any:
        """A new stage from where ``state`` is, at rest, with new parameters."""

    def run(self, state: Any, n_steps: int) -> Any:
        """Up to ``n_steps`` more steps of each running replica."""

    def report(self, state: Any) -> Report:
        ...

    def stop(self, state: Any, mask: np.ndarray, status: np.ndarray) -> Any:
        """Set the status of the replicas ``mask`` (B,) to ``status`` (B,)."""

    def positions(self, state: Any) -> tuple[np.ndarray, np.ndarray]:
        """Fractional positions (B, N, d) and boxes (B, d), float64."""
