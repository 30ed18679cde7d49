"""Cost estimates before heavy work, checked against a time budget.

Every solver estimates its work before it starts it (the path solver once the candidate
tree is known, the coverage solver per transmitter, the optical estimators from the
path count, the tunnel launcher from the rays) and refuses a run estimated to take
longer than the budget, with the estimate and the way to raise it. The budget is a
wall time [s]: ``budget_s`` of the solver, else ``RAYPATH_BUDGET_S``, else
:data:`DEFAULT_BUDGET_S`. The estimates divide counts by throughputs measured on two
cores of the development machine (:data:`RATES`), so they are right to within a
small factor, which is what a guard against runaways needs. The candidate tree has
its own limit in memory (:data:`raypath.simulator.paths.candidates.MAX_CANDIDATES`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from raypath.simulator.errors import RaypathError

DEFAULT_BUDGET_S = 3600.0
"""Longest estimated run accepted without raising the budget [s]."""

RATES = {
    "pair": 4e7,
    "interaction": 5e5,
    "area_candidate": 5e3,
    "optical_segment": 1.5e5,
    "tunnel_segment": 2e5,
}
"""Measured throughputs [1/s]: (candidate, receiver) pairs through the image method's
screen and validation (many receivers); candidate interactions (a candidate of depth d
counts d) through tree expansion, images and the screen's per-candidate work (what
limits a run to a few receivers: office, 3 receivers, depths 5-7); candidates of an exact area map (lit regions, street canyon at
2 m cells); ray segments of the optical estimators (continuation and next-event rays);
launched-ray segments of the tunnel engine."""


class BudgetError(RaypathError):
    """A run refused because its estimated time exceeds the budget."""


@dataclass(frozen=True)
class Estimate:
    """The estimated cost of a run: its time [s] and what it counts."""

    seconds: float
    work: str


def env_seconds(name: str, default: float, allow_zero: bool = False) -> float:
    """The environment variable ``name`` as a finite number of seconds (> 0, or >= 0 with
    ``allow_zero``), ``default`` when unset; a RaypathError naming it otherwise."""
    text = os.environ.get(name)
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and (value >= 0 if allow_zero else value > 0)):
        raise RaypathError(f"{name}={text!r}: must be a number of seconds "
                           f"{'>= 0' if allow_zero else '> 0'}")
    return value


def budget_seconds(budget_s: float | None = None) -> float:
    """The budget in force [s]: ``budget_s``, else ``RAYPATH_BUDGET_S``, else the default."""
    if budget_s is None:
        budget_s = env_seconds("RAYPATH_BUDGET_S", DEFAULT_BUDGET_S)
    if not (budget_s > 0 and math.isfinite(budget_s)):
        raise RaypathError(f"budget {budget_s!r}: must be a positive number of seconds")
    return float(budget_s)


def _clock(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    if seconds < 3 * 86400:
        return f"{seconds / 3600:.3g} h"
    return f"{seconds / 86400:.3g} days"


def check(estimate: Estimate, budget_s: float | None = None, factor: float = 1.0) -> Estimate:
    """``estimate`` when within ``factor`` times the budget; a BudgetError with the
    estimate otherwise (a factor above 1 for estimates extrapolated far ahead)."""
    limit = budget_seconds(budget_s)
    if estimate.seconds > factor * limit:
        raise BudgetError(f"estimated {_clock(estimate.seconds)} ({estimate.work}), over the "
                          f"budget of {_clock(limit)}; raise it (--budget SECONDS, or "
                          f"RAYPATH_BUDGET_S where raypath runs) or lower the orders, cells "
                          f"or samples")
    return estimate


def pairs(candidates: float, receivers: int, samples: int = 1,
          interactions: float | None = None) -> Estimate:
    """(candidate, receiver) pairs of the image method (``samples`` points per receiver)
    and the candidates' own work (``interactions``: the sum of their depths, default
    ``candidates``)."""
    n = float(candidates) * float(receivers) * samples
    per_candidate = float(candidates if interactions is None else interactions)
    return Estimate(n / RATES["pair"] + per_candidate / RATES["interaction"],
                    f"{_count(candidates)} candidate sequences x "
                    f"{receivers * samples:,} receiver points")


def tree_pairs(level_sizes: list, receivers: int, samples: int = 1) -> Estimate:
    """:func:`pairs` for a candidate tree of these level sizes (index 0: length 1)."""
    return pairs(sum(level_sizes), receivers, samples,
                 sum((k + 1) * n for k, n in enumerate(level_sizes)))


def _count(n: float) -> str:
    return f"{int(n):,}" if n < 1e15 else f"{n:.2g}"


def area_cells(candidates: int, cells: int) -> Estimate:
    """An exact area-averaged map: lit regions per candidate, scaled by the cell count
    relative to the measured map (5,734 cells)."""
    n = float(candidates) * max(1.0, cells / 5734.0) ** 0.5
    return Estimate(n / RATES["area_candidate"], f"{_count(candidates)} candidate sequences over "
                                                 f"{cells:,} cells (lit regions)")


def optical_segments(paths: int, bounces: int, starts: int, targets: int) -> Estimate:
    """Monte-Carlo optical paths: ``paths`` per start device, each up to ``bounces``
    reflections with a continuation ray and one next-event ray per target device."""
    n = float(paths) * starts * max(bounces, 1) * (1 + targets)
    return Estimate(n / RATES["optical_segment"],
                    f"{paths:,} paths x {starts} device(s) x {bounces} bounces x "
                    f"{1 + targets} rays per bounce")


def tunnel_segments(rays: int, max_reflections: int) -> Estimate:
    """Launched tunnel rays, each traced through up to ``max_reflections`` reflections."""
    n = float(rays) * (max_reflections + 1)
    return Estimate(n / RATES["tunnel_segment"],
                    f"{rays:,} rays x {max_reflections + 1} segments")
