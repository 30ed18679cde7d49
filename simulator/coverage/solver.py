"""Coverage maps: deterministic path gain over receiver grids, with no Monte-Carlo noise.

``CoverageSolver(...)(scene, transmitters, grid, frequency_hz) -> CoverageMap``.

Every grid point is a receiver of the deterministic path solver
(:class:`raypath.simulator.paths.solver.PathSolver`): each candidate face sequence is solved for
all the receivers of a tile at once, tiles are processed in turn (or in parallel
processes), so memory is bounded by the tile size and the map has no sampling
noise. Per cell:

- ``path_gain_db``: ``10 log10 sum_i |a_i|^2`` (incoherent sum, the planning
  quantity; ``coherent=True`` gives ``|sum_i a_i exp(-j 2 pi f tau_i)|^2``);
  ``-inf`` where no path reaches;
- ``num_paths`` and ``strongest`` (the interaction string of the strongest path,
  ``"LOS"``, ``"R"``, ``"RT"``, ...);
- with ``sub_samples = k``, each cell is the linear average over a ``k x k`` set
  of points at the centres of its sub-cells (a cell-averaged map, comparable with
  Sionna RT's radio maps, which deposit power into cells); ``cell_average="area"``
  gives the exact area average instead, from each path's lit region on the plane;
- cells inside closed bodies (buildings) are masked: reported in ``mask``, not as
  deep fades.

With several transmitters the map holds one layer per transmitter, the
best-server index and the SINR of the best server against the sum of the others
(received powers from ``tx_power_dbm``; noise ``noise_dbm``).

Edge diffraction (``max_num_diffractions = D > 0``, ``diffraction_lit_region``,
``diffraction_model`` as in :class:`raypath.simulator.paths.solver.PathSolver`): the path tree then
holds the candidates with wedges (``D`` in any position, e.g. ``D``, ``RD``, ``DR``),
each length in a group of its own, solved for all the receivers of a tile by
:func:`raypath.simulator.paths.diffraction.solve_candidates`. Before any Keller point is solved,
a lossless receiver-side screen keeps only the (candidate, receiver) pairs whose
receiver, mapped back through the reflections after the last edge ``AB``, lies
between the Keller cones at ``A`` and ``B`` (half-angles fixed by the source image
for a first diffraction, interval bounds after an earlier edge), in the wedge's
free sector and beyond the unfolded planes of the faces after the edge, tested on
receiver tiles (bounding spheres) and then per receiver. Point maps equal the path
solver's incoherent sums at the same points (tests/test_coverage_diffraction.py,
1e-9). With adaptive cell averaging a diffracted candidate goes through the same
refinement as any other (cells where its validity changes between the corners and
their neighbours, and cells whose corner powers spread over ``refine_db``); its
refined cells take the mean power over the sub-sample points reached, since its
field is steep across its transition zones. ``strongest`` and the metadata's
``mechanisms`` name the diffracted types (``"D"``, ``"RD"``, ...).
"""

from __future__ import annotations

import copy
import time
from typing import Any, Callable, Literal

import numpy as np
import numpy.typing as npt

from raypath.simulator import budget
from raypath.simulator.coverage import area as coverage_area
from raypath.simulator.coverage.grid import Grid, point_grid
from raypath.simulator.coverage.result import CoverageMap, canonical_types
from raypath.simulator.coverage.tasks import PAIR_CHUNK, pairs_task, points_task
from raypath.simulator.coverage.tree import PathTree, path_tree
from raypath.simulator.errors import RaypathError
from raypath.simulator.interactions import INTERACTION_LETTERS
from raypath.simulator.paths.accuracy import UTD_MIN_KS, material_validity
from raypath.simulator.paths.accuracy import summary as accuracy_summary
from raypath.simulator.paths.pruning import get_generator
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.plan import Stages, build_structures, plan_paths
from raypath.simulator.scene.checks import device_warnings, inside_closed_bodies
from raypath.simulator.tasks import SHARED, chunks, merge_stats, run_tasks

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

CellAverage = Literal["points", "adaptive", "area"]


class CoverageSolver:
    """Configured coverage-map computation.

    Parameters
    ----------
    max_num_reflections, max_num_transmissions, max_depth, surface_model
        Passed to :class:`raypath.simulator.paths.solver.PathSolver`.
    los : bool
        Include the line-of-sight path (False: only the interaction orders, e.g. to add
        a map of one mechanism to another's).
    max_num_diffractions, diffraction_lit_region, diffraction_model
        Edge diffraction, as in :class:`raypath.simulator.paths.solver.PathSolver` (the path tree then
        holds candidates with wedges, solved by :mod:`raypath.simulator.paths.diffraction` behind its
        receiver-side Keller-cone screen).
    pruning : {"auto", "graph", "visible", "beam", "none"}
        Candidate generator (:mod:`raypath.simulator.paths.candidates`, :class:`RootVisibleBeam`);
        ``"auto"`` (default) lets the planner choose (:func:`raypath.simulator.plan.plan_paths`):
        the visibility graph when it is cached or when its cost model says the build
        pays over the map's transmitters and cells, else beam or visible-root pruning.
        All give the same paths.
    sub_samples : int
        k: each cell is averaged over k x k points (1: the cell centre).
    cell_average : {"points", "adaptive", "area"}
        ``"points"``: every cell averages its k x k sub-sample points (all candidates at
        every point). ``"area"`` (plane grids, incoherent sums; :mod:`raypath.simulator.coverage.area`):
        the exact area average of the path power over each cell: every reflection /
        transmission candidate's lit region on the grid plane is computed as polygons
        (its unfolded beam through its faces minus the shadows of the unfolded
        occluders, :mod:`raypath.simulator.coverage.lit_regions`); a cell lit in full gets the mean of
        the corner powers (k x k sub-cell centres where they spread over
        ``refine_db``), a partly lit cell its lit fraction times the power at the lit
        part's centroid. No receiver ray is cast and no footprint is missed; candidates
        with diffractions, and those whose source image lies on the grid plane, go
        through the adaptive method. ``"adaptive"`` (plane grids, incoherent sums):
        every candidate is solved at the cell *corners*; a cell where it reaches all four
        corners gets the mean of the four corner powers (trapezoidal rule), a cell where it reaches one to
        three corners (a shadow or footprint boundary crosses it), and its neighbours
        where it reaches no corner, is refined with that candidate alone at the k x k
        sub-sample points: the fraction of points reached times the power of the path to
        the reached point nearest their centroid (for a candidate with diffractions,
        whose field is steep across its transition zones where its validity changes
        without the lit region, the mean power over the points reached). A cell where
        it reaches all four
        corners with powers spread over more than ``refine_db`` (a diffracted field in
        its transition zone, a path near the transmitter) is refined with the mean power
        over the sub-sample points (the trapezoidal rule errs by ~0.16 dB for a
        log-linear spread of 3 dB). A candidate that reaches no corner of a
        cell nor of its neighbours is taken as absent there (a footprint smaller than a
        cell can be missed, as by any point sampling).
    refine_db : float
        Corner power spread [dB] above which adaptive averaging refines a (candidate,
        cell) pair that reaches all four corners (``inf``: never).
    coherent : bool
        Coherent sum of the path fields instead of the incoherent power sum (only with
        ``cell_average="points"``).
    tile_size : int
        Receivers solved together (bounds memory).
    workers : int
        Processes for the tiles (forked; 1: serial). The map does not depend on it.
    tx_power_dbm : float
        Transmit power for ``rx_power_dbm`` and the SINR [dBm].
    noise_dbm : float
        Noise power added to the interference in the SINR [dBm].
    mask_buildings : bool
        Mask cells inside closed bodies.
    budget_s : float, optional
        Refuse a map estimated to take longer [s] (:meth:`estimate`; default
        ``RAYPATH_BUDGET_S`` or one hour), checked once each transmitter's tree is built.
    """

    def __init__(self, max_num_reflections: int = 3, max_num_transmissions: int = 0,
                 max_depth: int | None = None, pruning: str = "auto",
                 surface_model: str = "sionna_slab", sub_samples: int = 1,
                 coherent: bool = False, tile_size: int = 32768, tx_power_dbm: float = 0.0,
                 noise_dbm: float = -np.inf, mask_buildings: bool = True,
                 cell_average: CellAverage = "points", workers: int = 1,
                 max_num_diffractions: int = 0, diffraction_lit_region: bool = True,
                 diffraction_model: str = "luebbers", refine_db: float = 3.0,
                 los: bool = True, budget_s: float | None = None) -> None:
        if int(sub_samples) != sub_samples or not 1 <= sub_samples <= 16:
            raise RaypathError(f"sub_samples must be an integer in [1, 16], got {sub_samples!r}")
        if int(tile_size) != tile_size or tile_size < 1:
            raise RaypathError(f"tile_size must be a positive integer, got {tile_size!r}")
        if cell_average not in ("points", "adaptive", "area"):
            raise RaypathError("cell_average must be 'points', 'adaptive' or 'area', "
                               f"got {cell_average!r}")
        if cell_average != "points" and coherent:
            raise RaypathError(f"{cell_average} cell averaging sums powers: use "
                               "cell_average='points' for a coherent map")
        if int(workers) != workers or workers < 1:
            raise RaypathError(f"workers must be a positive integer, got {workers!r}")
        get_generator(pruning)  # validates the name
        self.paths = PathSolver(max_num_reflections=max_num_reflections,
                                max_num_transmissions=max_num_transmissions,
                                max_depth=max_depth, los=los, pruning="beam",
                                surface_model=surface_model,
                                max_num_diffractions=max_num_diffractions,
                                diffraction_lit_region=diffraction_lit_region,
                                diffraction_model=diffraction_model)
        if not refine_db > 0:
            raise RaypathError(f"refine_db must be a positive spread [dB], got {refine_db!r}")
        self.refine_db = float(refine_db)
        self.budget_s = budget_s
        self.pruning = pruning
        self.sub_samples = int(sub_samples)
        self.cell_average = cell_average
        self.coherent = bool(coherent)
        self.tile_size = int(tile_size)
        self.workers = int(workers)
        self.tx_power_dbm = float(tx_power_dbm)
        self.noise_dbm = float(noise_dbm)
        self.mask_buildings = bool(mask_buildings)

    def settings(self) -> dict[str, Any]:
        return {**self.paths.settings(), "pruning": self.pruning,
                "sub_samples": self.sub_samples, "cell_average": self.cell_average,
                "refine_db": self.refine_db,
                "coherent": self.coherent, "tile_size": self.tile_size,
                "tx_power_dbm": self.tx_power_dbm, "noise_dbm": self.noise_dbm}

    def estimate(self, candidates: int | list, grid: Grid, n_tx: int = 1) -> budget.Estimate:
        """The estimated time of a map of ``n_tx`` transmitters with ``candidates``
        candidate sequences each, or that many per sequence length (a list, index 0:
        length 1) (:mod:`raypath.simulator.budget`)."""
        sizes = [float(c) for c in candidates] if isinstance(candidates, (list, tuple)) \
            else [float(candidates)]
        if self.cell_average == "area":
            one = budget.area_cells(sum(sizes), grid.num_cells)
        elif self.cell_average == "adaptive":
            ny, nx = grid.shape if len(grid.shape) == 2 else (grid.num_cells, 1)
            one = budget.tree_pairs(sizes, (ny + 1) * (nx + 1))
        else:
            one = budget.tree_pairs(sizes, grid.num_cells, self.sub_samples ** 2)
        return budget.Estimate(one.seconds * n_tx, f"{n_tx} transmitter(s): {one.work}")

    def __call__(self, scene, transmitters: npt.ArrayLike, grid: Grid | npt.ArrayLike,
                 frequency_hz: float, progress: Callable[[float], None] | None = None,
                 transmitter_names: list[str] | None = None) -> CoverageMap:
        """The coverage map of ``transmitters`` over ``grid`` at ``frequency_hz``.

        Parameters
        ----------
        scene : Scene
            From :func:`raypath.load_scene`.
        transmitters : (n_tx, 3) or (3,) float
            Transmitter positions [m]; one layer each, plus best server and SINR.
        grid : Grid or (n, 3) float
            A :func:`plane_grid` (cells of a horizontal plane) or :func:`point_grid`;
            an array of points [m] is taken as a point grid.
        frequency_hz : float
            Carrier frequency [Hz].
        progress : callable, optional
            ``progress(fraction)`` as tiles complete.
        transmitter_names : list of str, optional
            Names of the transmitters in the warnings (a transmitter inside a closed
            object, below the floor or outside the footprint; default their indices).
        """
        if not isinstance(grid, Grid):
            if isinstance(frequency_hz, Grid) or np.ndim(grid) == 0:
                raise RaypathError("CoverageSolver is called as solver(scene, transmitters, "
                                   "grid, frequency_hz): the grid comes before the frequency")
            grid = point_grid(grid)
        t0 = time.perf_counter()
        txs = np.asarray(transmitters, dtype=np.float64).reshape(-1, 3)
        if not len(txs) or not np.all(np.isfinite(txs)):
            raise RaypathError("give at least one finite transmitter position")
        f = float(frequency_hz) if np.ndim(frequency_hz) == 0 else np.nan
        if not np.isfinite(f) or f <= 0:
            raise RaypathError(f"frequency must be a positive number of hertz, got {frequency_hz!r}")
        adaptive = self.cell_average != "points"
        if adaptive and grid.cell_m is None:
            raise RaypathError(f"{self.cell_average} cell averaging needs a plane grid "
                               "(plane_grid)")
        stages = Stages()
        n_tx, n_cells = len(txs), grid.num_cells
        with stages("plan"):
            plan = plan_paths(scene, self.paths, kind="coverage", n_transmitters=n_tx,
                              n_receivers=n_cells * self.sub_samples ** 2,
                              pruning=self.pruning, cell_average=self.cell_average)
        build_structures(scene, plan, stages)
        pruning = plan.settings["pruning"] or "beam"
        paths = self.paths
        if plan.settings["max_num_diffractions"] != paths.max_num_diffractions:
            paths = copy.copy(paths)          # diffraction asked, the scene has no wedge
            paths.max_num_diffractions = 0
            paths.max_depth = min(paths.max_depth,
                                  paths.max_num_reflections + paths.max_num_transmissions)
        with stages("structures"):
            mask = (inside_closed_bodies(scene, grid.points) if self.mask_buildings
                    else np.zeros(grid.num_cells, dtype=bool))
        acc = _Layers(n_tx, n_cells, paths.max_depth)
        warnings: set[str] = set(device_warnings(scene, txs, "transmitter", transmitter_names))
        stats: dict[str, float] = {}
        timings = {"tree_s": 0.0, "trace_and_field_s": 0.0}
        candidates = []
        tree_stats: list[dict] = []
        for t, tx in enumerate(txs):
            t1 = time.perf_counter()
            def cost_check(level_sizes: list, factor: float) -> None:
                budget.check(self.estimate(level_sizes, grid, n_tx), self.budget_s, factor)

            tree = path_tree(scene, tx, paths, pruning, cost_check,
                             wedges=plan.uses("wedges"))
            candidates.append(tree.num_candidates)
            tree_stats.append(dict(tree.stats, tree_s=tree.seconds))
            cost_check(tree.level_sizes, 1.0)
            t2 = time.perf_counter()
            timings["tree_s"] += t2 - t1
            stages.add("geometric", t2 - t1)
            SHARED.update(scene=scene, tree=tree, tx=tx, los=self.paths.los, frequency_hz=f,
                           surface_model=self.paths.surface_model,
                           lit_region=self.paths.diffraction_lit_region,
                           diffraction_model=self.paths.diffraction_model)
            try:
                if self.cell_average == "area":
                    self._area_layer(acc, t, grid, mask, warnings, stats)
                elif adaptive:
                    self._adaptive_layer(acc, t, grid, mask, warnings, stats)
                else:
                    self._points_layer(acc, t, grid, mask, warnings, stats)
            finally:
                SHARED.clear()
            timings["trace_and_field_s"] += time.perf_counter() - t2
            stages.add("geometric_and_physical", time.perf_counter() - t2)
            if progress:
                progress((t + 1) / n_tx)
        if stats.get("boolean_snapped") or stats.get("boolean_failed"):
            warnings.add(f"lit regions: {stats.get('boolean_snapped', 0)} polygon booleans "
                         "failed in floating point and were repaired and snap-rounded; "
                         f"{stats.get('boolean_failed', 0)} failed every try and their "
                         "candidates went to the adaptive point method")
        meta = {"solver": self.settings(), "pruning_used": pruning, "scene": scene.name,
                "scene_hash": scene.content_hash, "frequency_hz": f, "cells": n_cells,
                "masked_cells": int(mask.sum()), "mechanisms": _mechanisms(paths),
                "candidates_per_transmitter": candidates, "trees": tree_stats,
                "stats": stats, "timings": timings,
                "seconds": time.perf_counter() - t0, "warnings": sorted(warnings),
                "plan": plan.as_dict(), "timings_s": stages.as_dict()}
        cmap = acc.finish(grid, f, txs, mask, self.tx_power_dbm, self.noise_dbm, meta)
        meta["errors"] = {"truncation": acc.truncation(),
                          "cell_averaging": cell_averaging_error(
                              cmap.path_gain_db, self.cell_average, self.sub_samples,
                              self.refine_db),
                          "utd": {"min_ks": None, "threshold": UTD_MIN_KS,
                                  "note": "checked per path by PathSolver; maps use the same "
                                          "model"} if "D" in plan.mechanisms else None,
                          "materials_outside_validity": material_validity(scene, f)}
        return cmap

    # ------------------------------------------------------------- uniform points
    def _points_layer(self, acc: "_Layers", t: int, grid: Grid, mask, warnings, stats) -> None:
        live = np.flatnonzero(~mask)
        k2 = self.sub_samples ** 2
        SHARED.update(cells=live, k=self.sub_samples, grid=grid)
        results = run_tasks(points_task, chunks(len(live) * k2, self.tile_size), self.workers)
        for rx, key, a, delay, warn, st in results:
            warnings.update(warn)
            merge_stats(stats, st)
            p = np.abs(a) ** 2
            cells = live[rx // k2]
            if self.coherent:
                phasor = a * np.exp(-2j * np.pi * SHARED["frequency_hz"] * delay)
                touched, inv = np.unique(rx, return_inverse=True)
                field_sum = np.zeros(len(touched), dtype=np.complex128)
                np.add.at(field_sum, inv.reshape(-1), phasor)
                np.add.at(acc.power[t], live[touched // k2], np.abs(field_sum) ** 2 / k2)
            else:
                np.add.at(acc.power[t], cells, p / k2)
            np.add.at(acc.counts[t], cells, 1)
            acc.strongest_update(t, cells, p, key, SHARED["tree"])
        acc.counts[t] //= k2

    # ------------------------------------------------------------ exact cell areas
    def _area_layer(self, acc: "_Layers", t: int, grid: Grid, mask, warnings, stats) -> None:
        """Exact area averaging (:mod:`raypath.simulator.coverage.area`); the candidates it cannot
        take (diffractions, source images on the grid plane) through the adaptive method."""
        s = SHARED
        tree, tx = s["tree"], s["tx"]
        parts, left, los_left = coverage_area.area_contributions(
            s["scene"], tree, tx, s["los"], grid, mask, s["frequency_hz"], s["surface_model"],
            self.sub_samples, self.refine_db, stats, warnings, self.workers)
        for cells, key, value in parts:
            np.add.at(acc.power[t], cells, value)
            np.add.at(acc.counts[t], cells, 1)
            acc.strongest_update(t, cells, value, key, tree)
        if not left and not los_left:
            return
        groups = tuple((tree.groups[g][0][idx], tree.groups[g][1][idx],
                        None if tree.groups[g][2] is None else tree.groups[g][2][idx])
                       for g, idx in left)
        rest = PathTree(tree.geometry, groups, tree.pruning, 0.0, tree.wedges)
        stats["candidates_point_method"] = (stats.get("candidates_point_method", 0)
                                            + sum(len(g[0]) for g in groups) + int(los_left))
        s.update(tree=rest, los=los_left)
        try:
            self._adaptive_layer(acc, t, grid, mask, warnings, stats)
        finally:
            s.update(tree=tree, los=self.paths.los)

    # ------------------------------------------------------------ adaptive cells
    def _adaptive_layer(self, acc: "_Layers", t: int, grid: Grid, mask, warnings, stats) -> None:
        """Adaptive cell averaging, in bands of cell rows sized by ``tile_size`` corners.

        A band solves the corners of its rows plus one halo row of cells on each side,
        so that the cells next to the band are classified too (for the neighbour
        refinement); it keeps only its own rows, and the map does not depend on the band
        height."""
        ny, nx = grid.shape
        rows = max(1, self.tile_size // (nx + 1) - 3)
        for y0 in range(0, ny, rows):
            self._adaptive_band(acc, t, grid, ~mask, y0, min(ny, y0 + rows), warnings, stats)

    def _adaptive_band(self, acc: "_Layers", t: int, grid: Grid, live, y0: int, y1: int,
                       warnings, stats) -> None:
        """Adaptive cells of rows ``y0:y1``: every candidate solved at the corners of the
        band's live cells (and a halo row); cells a candidate reaches at all four corners
        with powers within ``refine_db`` take their mean, the others (and steep fields)
        are refined at ``sub_samples**2`` points."""
        ny, nx = grid.shape
        h0, h1 = max(0, y0 - 1), min(ny, y1 + 1)
        cells_band = h0 * nx + np.flatnonzero(live[h0 * nx:h1 * nx])
        if not len(cells_band):
            return
        key, corner, p = self._corner_powers(grid, cells_band, warnings, stats)
        key4, cell4, p4 = _corner_cells(key, corner, p, grid.shape, h0, h1, live)
        n_cells = ny * nx
        pair = (key4 + 1) * n_cells + cell4
        uniq, inv = np.unique(pair, return_inverse=True)
        count = np.bincount(inv.reshape(-1), minlength=len(uniq))
        total = np.bincount(inv.reshape(-1), weights=p4, minlength=len(uniq))
        pair_key, pair_cell = uniq // n_cells - 1, uniq % n_cells
        full = count == 4
        # A candidate reaching all four corners with powers spread over more than
        # refine_db (a diffracted field in its transition zone, a path close to the
        # transmitter) is refined too, its field evaluated at every sub-sample point.
        p_max = np.full(len(uniq), -np.inf)
        p_min = np.full(len(uniq), np.inf)
        np.maximum.at(p_max, inv.reshape(-1), p4)
        np.minimum.at(p_min, inv.reshape(-1), p4)
        steep = full & (p_max > p_min * 10.0 ** (self.refine_db / 10.0))
        full &= ~steep
        # Refine the (candidate, cell) pairs that reach only some corners, and the
        # neighbours of those cells where the candidate reaches no corner (the ends of
        # footprint slivers narrower than a cell).
        part = np.flatnonzero(~full & ~steep)
        pair_key, pair_cell, part = _dilate(pair_key, pair_cell, part, grid.shape, live)
        every = _diffracted(SHARED["tree"], pair_key)
        every[np.flatnonzero(steep)] = True
        part = np.concatenate([part, np.flatnonzero(steep)])
        own = (pair_cell >= y0 * nx) & (pair_cell < y1 * nx)     # this band's rows only
        full = np.flatnonzero(full & own[:len(full)])
        part = part[own[part]]
        steep_own = np.flatnonzero(steep & own[:len(steep)])
        stats["cells_x_candidates_steep"] = (stats.get("cells_x_candidates_steep", 0)
                                             + len(steep_own))
        stats["cells_x_candidates_full"] = stats.get("cells_x_candidates_full", 0) + len(full)
        stats["cells_x_candidates_refined"] = (stats.get("cells_x_candidates_refined", 0)
                                               + len(part))
        contrib = [(pair_key[full], pair_cell[full], total[full] / 4)]
        if len(part):
            contrib += self._refined(grid, pair_key[part], pair_cell[part], every[part],
                                     warnings, stats)
        ck, cc, cv = (np.concatenate([c[i] for c in contrib]) for i in range(3))
        # One contribution per (candidate, cell).
        uniq, inv = np.unique((ck + 1) * n_cells + cc, return_inverse=True)
        value = np.bincount(inv.reshape(-1), weights=cv, minlength=len(uniq))
        ck, cc = uniq // n_cells - 1, uniq % n_cells
        np.add.at(acc.power[t], cc, value)
        np.add.at(acc.counts[t], cc, 1)
        acc.strongest_update(t, cc, value, ck, SHARED["tree"])

    def _corner_powers(self, grid: Grid, cells: IntArray, warnings, stats):
        """Every candidate solved at the corners of ``cells`` (corner lattice
        (ny + 1, nx + 1)): per path its candidate key, corner id and power [1]."""
        nx = grid.shape[1]
        h = float(grid.cell_m)
        iy, ix = np.divmod(cells, nx)
        corner_ids = np.unique(np.concatenate([(iy + a) * (nx + 1) + (ix + b)
                                               for a in (0, 1) for b in (0, 1)]))
        cy, cx = np.divmod(corner_ids, nx + 1)
        corners = np.stack([grid.x[0] - h / 2 + cx * h, grid.y[0] - h / 2 + cy * h,
                            np.full(len(cx), grid.height_m)], axis=1)
        SHARED["points"] = corners
        results = run_tasks(points_task, chunks(len(corners), self.tile_size), self.workers)
        keys, ids, powers = [], [], []
        for rx, key, a, _, warn, st in results:
            warnings.update(warn)
            merge_stats(stats, st)
            keys.append(key)
            ids.append(corner_ids[rx])
            powers.append(np.abs(a) ** 2)
        return np.concatenate(keys), np.concatenate(ids), np.concatenate(powers)

    def _refined(self, grid: Grid, pair_key, pair_cell, pair_every, warnings, stats) -> list:
        """(candidate, cell) pairs solved at ``sub_samples**2`` points per cell: one
        ``(keys, cells, mean power)`` contribution per task."""
        k = self.sub_samples
        k2 = k * k
        SHARED.update(grid=grid, k=k, pair_key=pair_key, pair_cell=pair_cell,
                      pair_every=pair_every)
        results = run_tasks(pairs_task, chunks(len(pair_key), max(1, PAIR_CHUNK // k2)),
                            self.workers)
        out = []
        for cells, kk, count, p, warn, st in results:
            warnings.update(warn)
            merge_stats(stats, st)
            out.append((kk, cells, p * count / k2))
        return out


def _corner_cells(key, corner, p, shape, h0: int, h1: int, live):
    """Each corner's paths attributed to the up to four live cells (rows ``h0:h1``) that
    share the corner: per entry the candidate key, cell and power."""
    ny, nx = shape
    ky, kx = np.divmod(corner, nx + 1)
    key4, cell4, p4 = [], [], []
    for a in (0, 1):
        for b in (0, 1):
            cyy, cxx = ky - a, kx - b
            ok = (cyy >= h0) & (cyy < h1) & (cxx >= 0) & (cxx < nx)
            c = cyy[ok] * nx + cxx[ok]
            ok2 = live[c]
            key4.append(key[ok][ok2])
            cell4.append(c[ok2])
            p4.append(p[ok][ok2])
    return np.concatenate(key4), np.concatenate(cell4), np.concatenate(p4)

def _diffracted(tree: PathTree, key: IntArray) -> npt.NDArray[np.bool_]:
    """(len(key),) whether each candidate key (-1: LOS) has a diffraction."""
    group = np.searchsorted(tree.offsets, key, side="right") - 1
    flags = np.array([g[2] is None for g in tree.groups] + [False], dtype=bool)
    return flags[group].copy()      # group -1 (LOS) reads the final False


def _dilate(pair_key: IntArray, pair_cell: IntArray, part: IntArray, shape: tuple[int, int],
            live: npt.NDArray[np.bool_]) -> tuple[IntArray, IntArray, IntArray]:
    """Add to the refined pairs ``part`` the 8 neighbours (live cells) of each refined cell,
    for the same candidate, that are not pairs yet; returns the extended pair arrays."""
    ny, nx = shape
    n_cells = ny * nx
    existing = (pair_key + 1) * n_cells + pair_cell
    ky, kx = np.divmod(pair_cell[part], nx)
    extra = []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy == 0 and dx == 0:
                continue
            yy, xx = ky + dy, kx + dx
            ok = (yy >= 0) & (yy < ny) & (xx >= 0) & (xx < nx)
            c = yy[ok] * nx + xx[ok]
            ok2 = live[c]
            extra.append((pair_key[part][ok][ok2] + 1) * n_cells + c[ok2])
    extra = np.setdiff1d(np.concatenate(extra), existing) if extra else np.zeros(0, np.int64)
    start = len(pair_key)
    pair_key = np.concatenate([pair_key, extra // n_cells - 1])
    pair_cell = np.concatenate([pair_cell, extra % n_cells])
    return pair_key, pair_cell, np.concatenate([part, start + np.arange(len(extra))])


class _Layers:
    """Per-transmitter accumulators of a map: power, path counts, strongest path type."""

    def __init__(self, n_tx: int, n_cells: int, last_order: int = 0) -> None:
        self.power = np.zeros((n_tx, n_cells))
        self.last_order = int(last_order)
        self.last_order_power = np.zeros((n_tx, n_cells))
        self.counts = np.zeros((n_tx, n_cells), dtype=np.int64)
        self.strongest = np.full((n_tx, n_cells), -1, dtype=np.int64)
        self.best_path = np.zeros((n_tx, n_cells))
        self.types: dict[str, int] = {}

    def strongest_update(self, t: int, cells: IntArray, p: FloatArray, key: IntArray,
                         tree: PathTree) -> None:
        """Record the type of the strongest contribution per cell (keys: candidate keys)."""
        if not len(p):
            return
        if self.last_order > 0:
            np.add.at(self.last_order_power[t], cells,
                      np.where(_key_orders(key, tree) == self.last_order, p, 0.0))
        codes = _key_codes(key, tree, self.types)
        order = np.argsort(p, kind="stable")  # later (stronger) writes win
        better = p[order] > self.best_path[t, cells[order]]
        sel = order[better]
        self.best_path[t, cells[sel]] = p[sel]
        self.strongest[t, cells[sel]] = codes[sel]

    def finish(self, grid: Grid, frequency_hz: float, txs: FloatArray, mask, tx_power_dbm: float,
               noise_dbm: float, meta: dict) -> CoverageMap:
        with np.errstate(divide="ignore"):
            gain_db = 10.0 * np.log10(self.power)
        gain_db[:, mask] = -np.inf
        counts = np.where(np.isfinite(gain_db), self.counts, 0)
        strongest = np.where(np.isfinite(gain_db), self.strongest, -1)
        rx_dbm = gain_db + tx_power_dbm
        best = np.where(np.isfinite(gain_db).any(axis=0), np.argmax(gain_db, axis=0), -1)
        milliwatts = np.where(np.isfinite(rx_dbm), 10.0 ** (rx_dbm / 10.0), 0.0)
        signal = np.take_along_axis(milliwatts, np.maximum(best, 0)[None], axis=0)[0]
        noise = 10.0 ** (noise_dbm / 10.0) if np.isfinite(noise_dbm) else 0.0
        interference = milliwatts.sum(axis=0) - signal + noise
        with np.errstate(divide="ignore", invalid="ignore"):
            sinr = np.where(best >= 0, 10.0 * np.log10(signal / interference), -np.inf)
        shape, n_tx = grid.shape, len(txs)
        types = canonical_types(self.types)
        if types:
            recode = np.empty(len(self.types), dtype=np.int64)
            recode[[self.types[t] for t in types]] = np.arange(len(types))
            strongest = np.where(strongest >= 0, recode[np.maximum(strongest, 0)], -1)
        return CoverageMap(
            grid=grid, frequency_hz=frequency_hz, transmitters=txs,
            path_gain_db=gain_db.reshape((n_tx,) + shape),
            rx_power_dbm=rx_dbm.reshape((n_tx,) + shape),
            num_paths=counts.reshape((n_tx,) + shape),
            strongest=strongest.reshape((n_tx,) + shape),
            path_types=types, mask=mask.reshape(shape),
            best_server=best.reshape(shape), sinr_db=sinr.reshape(shape), metadata=meta)


    def truncation(self) -> dict:
        """Per transmitter, the order-truncation estimate over the cells that receive
        power: max, median, 95th percentile of (last-order power / total)
        (:mod:`raypath.simulator.paths.accuracy`)."""
        ratio = np.divide(self.last_order_power, self.power,
                          out=np.zeros_like(self.power), where=self.power > 0)
        return {"last_order": self.last_order,
                "meaning": "power of the last order over the total, over the cells reached",
                "per_transmitter": [accuracy_summary(r[p > 0]) for r, p in
                                    zip(ratio, self.power)],
                **accuracy_summary(ratio[self.power > 0])}


def _key_orders(key: IntArray, tree: PathTree) -> IntArray:
    """Interactions of each candidate key (-1: LOS, order 0)."""
    offsets = tree.offsets
    lengths = np.array([g[0].shape[1] for g in tree.groups] + [0], dtype=np.int64)
    g = np.searchsorted(offsets, key, side="right") - 1
    return np.where(key < 0, 0, lengths[np.clip(g, 0, len(lengths) - 1)])


def cell_averaging_error(path_gain_db: FloatArray, cell_average: str, sub_samples: int,
                         refine_db: float) -> dict:
    """How far a cell's value may be from the cell's true area average [dB].

    ``area``: exact (0). ``adaptive``: un-refined cells take the mean of four corner
    powers within ``refine_db`` of each other, so half of it bounds them; refined cells
    as points. ``points``: a first-order estimate, half the largest change to the four
    neighbouring cells (the field's variation over one cell), divided by
    ``sub_samples`` (the sample spacing shrinks by that factor); max, median and 95th
    percentile over the cells with finite values.
    """
    if cell_average == "area":
        return {"method": "area", "bound_db": 0.0, "meaning": "exact area average"}
    g = np.asarray(path_gain_db, dtype=np.float64)
    g = g.reshape((-1,) + g.shape[-2:]) if g.ndim >= 2 else g.reshape(1, -1, 1)
    spread = np.zeros(g.shape)
    finite = np.isfinite(g)
    g = np.where(finite, g, 0.0)
    for axis in (1, 2):
        for shift in (1, -1):
            other = np.roll(g, shift, axis=axis)
            ok = finite & np.roll(finite, shift, axis=axis)
            edge = np.zeros(g.shape, dtype=bool)
            index = [slice(None)] * 3
            index[axis] = 0 if shift == 1 else -1
            edge[tuple(index)] = True
            diff = np.where(ok & ~edge, np.abs(g - other), 0.0)
            spread = np.maximum(spread, diff)
    estimate = spread[finite] / (2.0 * sub_samples)
    out = {"method": cell_average, **accuracy_summary(estimate),
           "meaning": "half the largest change to a neighbouring cell / sub_samples [dB]"}
    if cell_average == "adaptive":
        out["bound_db"] = refine_db / 2.0
        out["meaning"] = ("un-refined cells within refine_db / 2; refined ones as "
                          "points: " + out["meaning"])
    return out


def _key_codes(key: IntArray, tree: PathTree, registry: dict[str, int]) -> IntArray:
    """Per candidate key (-1: LOS), the index in ``registry`` of its interaction string."""
    uniq, inverse = np.unique(key, return_inverse=True)
    offsets = tree.offsets
    codes = []
    for k in uniq:
        if k < 0:
            name = "LOS"
        else:
            g = int(np.searchsorted(offsets, k, side="right") - 1)
            row = tree.groups[g][1][k - offsets[g]]
            name = "".join(INTERACTION_LETTERS[int(c)] for c in row)
        codes.append(registry.setdefault(name, len(registry)))
    return np.asarray(codes, dtype=np.int64)[inverse.reshape(-1)]


def _mechanisms(solver: PathSolver) -> list[str]:
    out = ["LOS"] if solver.los else []
    if solver.max_num_reflections:
        out.append(f"reflection (up to {solver.max_num_reflections})")
    if solver.max_num_transmissions:
        out.append(f"transmission (up to {solver.max_num_transmissions})")
    if solver.max_num_diffractions:
        out.append(f"diffraction (up to {solver.max_num_diffractions}, "
                   f"{solver.diffraction_model}, lit region "
                   f"{'on' if solver.diffraction_lit_region else 'off'})")
    return out
