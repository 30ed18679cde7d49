"""Deterministic radio paths: line of sight, reflections, transmissions (image method), diffractions.

``PathSolver(...)(scene, transmitter, receivers, frequency_hz) -> PathSet``: a
configured callable returning an immutable result (as Sionna RT's
``PathSolver``). It runs two stages that can also be called separately:

Geometric stage (:meth:`PathSolver.trace`, frequency-free, :class:`PathGeometry`)
    1. Candidate face sequences from a pluggable generator
       (:mod:`raypath.simulator.paths.candidates`: brute force or beam-pruned, same result).
    2. For each group of candidates of one length, the image method over all
       receivers at once: the transmitter's images across the reflecting faces
       (a transmission leaves the image unchanged: rays are not deflected, as in
       Sionna RT), then back-tracking from every receiver towards the images.
       A screen first keeps the pairs whose receiver lies in the cones from the
       final image through every unfolded face (:func:`raypath.simulator.paths.image_method._unfolded_beam`), tested
       on tiles of receivers (bounding spheres) by matrix products, then on the
       receivers of the tiles that remain; the pairs
       are then compacted after each interaction, so the cost of the exact
       tests follows the pairs still alive, not candidates x receivers.
    3. Validation: each interaction point inside its face (point in one of the
       face's triangles, inclusive, so a point on the seam of two coplanar
       triangles counts once), the neighbouring path points strictly on the
       same side of a reflecting face and on opposite sides of a transmitting
       one, and every segment free of occluders except the faces it starts and
       ends on (one batched :meth:`RayCaster.occluded` call per group).
    Candidates with edge diffractions (``max_num_diffractions > 0``; wedges are
    candidate nodes in every generator) are split off each group and solved by
    :func:`raypath.simulator.paths.diffraction.solve_group` (Keller points by closed form or
    joint Newton on the unfolded length, same validation and occlusion).
Physical stage (:mod:`raypath.simulator.paths.field`: :func:`evaluate` at one frequency,
:func:`raypath.simulator.paths.field.path_response` vectorised over many)
    Interaction operators from the face materials (UTD operators of
    :mod:`raypath.simulator.paths.diffraction_field` for diffractions), spreading and antenna
    patterns at both ends; Sionna RT 2.2's ``a`` convention.

Notes
-----
Deliberate limits, each a measure-zero geometry:

- A path whose two consecutive reflection points coincide (it passes exactly
  through the edge of a concave corner, e.g. integer positions in a box room)
  has a zero-length segment and is dropped, as Sionna RT drops it; move a
  device by any amount and both orders of the double reflection are solved.
- Two coplanar triangles of *different* materials are different faces, so a
  reflection exactly on their common edge is found on both (one face's
  triangles are merged, so the seams inside a face never duplicate).
- A receiver exactly on a face is not reflected by that face (the segment
  would have zero length); its other paths are solved as usual.

References
----------
.. [1] ITU-R P.2040-3 (2023), eqs. 37, 43-44.
.. [2] Sionna RT 2.2.0, ``path_solvers/field_calculator.py``, ``utils/jones.py``.
.. [3] J. B. Allen, D. A. Berkley, "Image method for efficiently simulating
   small-room acoustics", JASA 65(4), 1979 (image sources for planar walls).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from raypath.simulator import budget
from raypath.simulator.errors import RaypathError
from raypath.simulator.io.visibility_cache import cached_graph
from raypath.simulator.paths import diffraction
from raypath.simulator.paths.accuracy import path_errors
from raypath.simulator.paths.candidates import FaceGeometry
from raypath.simulator.paths.diffraction_field import check_model
from raypath.simulator.paths.field import SURFACE_MODELS, SurfaceModel, evaluate
from raypath.simulator.paths.geometry import PathGeometry
from raypath.simulator.paths.graph_pruning import GraphPruned
from raypath.simulator.paths.image_method import assemble, solve_group
from raypath.simulator.paths.pathset import PathSet
from raypath.simulator.paths.pruning import get_generator
from raypath.simulator.plan import Plan, Stages, build_structures, plan_paths
from raypath.simulator.scene.devices import Receivers, Transmitter
from raypath.visibility.graph import GraphOptions, VisibilityGraph

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

MAX_RECEIVERS = 10_000_000


def _check_points(p: npt.ArrayLike, what: str) -> FloatArray:
    a = np.asarray(p, dtype=np.float64)
    if a.ndim == 1:
        a = a.reshape(1, -1)
    if a.ndim != 2 or a.shape[1] != 3:
        raise RaypathError(f"{what} must be (x, y, z) points, got shape {np.shape(p)}")
    if not np.all(np.isfinite(a)):
        raise RaypathError(f"{what} must be finite (got NaN or inf)")
    return a


class PathSolver:
    """Configured deterministic path solver (image method), see the module docstring.

    Parameters
    ----------
    max_num_reflections : int
        Most specular reflections per path (>= 0).
    max_num_transmissions : int
        Most transmissions through faces per path (>= 0).
    max_depth : int, optional
        Most interactions in all (Sionna's ``max_depth``); default the sum of both.
    los : bool
        Include the line-of-sight path.
    pruning : {"beam", "none", "graph", "visible", "auto"}
        Candidate generator (:mod:`raypath.simulator.paths.pruning`); ``"auto"`` picks
        one per scene (:func:`~raypath.simulator.paths.pruning.resolve_pruning`). The one
        used is recorded in the path set's ``metadata["stats"]["pruning"]``.
    surface_model : {"sionna_slab", "multilayer"}
        ``"sionna_slab"`` (default): Sionna RT's single slab, for direct comparison;
        ``"multilayer"``: the exact layer stack.
    max_num_diffractions : int
        Most edge diffractions per path, in any position (:mod:`raypath.simulator.paths.diffraction`).
    diffraction_lit_region : bool
        Keep diffracted paths outside the incident shadow too (Sionna's
        ``diffraction_lit_region``); False keeps only ``|phi - phi'| > pi``.
    diffraction_model : {"luebbers", "holm", "pec", "sionna"}
        Lossy-wedge coefficient (:mod:`raypath.simulator.paths.diffraction_field`).
    budget_s : float, optional
        Refuse a trace estimated to take longer [s] (:mod:`raypath.simulator.budget`;
        default ``RAYPATH_BUDGET_S`` or one hour).
    """

    def __init__(self, max_num_reflections: int = 3, max_num_transmissions: int = 0,
                 max_depth: int | None = None, los: bool = True, pruning: str = "beam",
                 surface_model: SurfaceModel = "sionna_slab", max_num_diffractions: int = 0,
                 diffraction_lit_region: bool = True, diffraction_model: str = "luebbers",
                 budget_s: float | None = None) -> None:
        for name, v in (("max_num_reflections", max_num_reflections),
                        ("max_num_transmissions", max_num_transmissions),
                        ("max_num_diffractions", max_num_diffractions)):
            if int(v) != v or v < 0:
                raise RaypathError(f"{name} must be an integer >= 0, got {v!r}")
        if max_depth is None:
            max_depth = max_num_reflections + max_num_transmissions + max_num_diffractions
        if int(max_depth) != max_depth or max_depth < 0:
            raise RaypathError(f"max_depth must be an integer >= 0, got {max_depth!r}")
        if surface_model not in SURFACE_MODELS:
            raise RaypathError(f"surface_model must be one of {SURFACE_MODELS}, "
                               f"got {surface_model!r}")
        self.max_num_reflections = int(max_num_reflections)
        self.max_num_transmissions = int(max_num_transmissions)
        self.max_depth = int(min(max_depth, max_num_reflections + max_num_transmissions
                                 + max_num_diffractions))
        self.max_num_diffractions = int(max_num_diffractions)
        self.diffraction_lit_region = bool(diffraction_lit_region)
        self.diffraction_model = check_model(diffraction_model)
        self.los = bool(los)
        self.generator = get_generator(pruning)
        self.pruning = pruning
        self.surface_model = surface_model
        self.budget_s = budget_s

    def settings(self) -> dict:
        return {"max_num_reflections": self.max_num_reflections,
                "max_num_transmissions": self.max_num_transmissions,
                "max_depth": self.max_depth, "los": self.los, "pruning": self.pruning,
                "surface_model": self.surface_model,
                "max_num_diffractions": self.max_num_diffractions,
                "diffraction_lit_region": self.diffraction_lit_region,
                "diffraction_model": self.diffraction_model}

    # ------------------------------------------------------------------ stages
    def plan(self, scene, n_receivers: int = 1, n_frequencies: int = 1,
             kind: str = "paths"):
        """The :class:`raypath.simulator.plan.Plan` of a trace of this solver on ``scene``:
        mechanisms, structures (built and skipped, with reasons), the pruning."""
        return plan_paths(scene, self, kind=kind, n_receivers=n_receivers,
                          n_frequencies=n_frequencies)

    def trace(self, scene, transmitters: npt.ArrayLike | Transmitter,
              receivers: npt.ArrayLike | Receivers, *, plan: Plan | None = None,
              stages: Stages | None = None) -> PathGeometry:
        """Geometric stage (frequency-free): every valid path from the transmitter
        ((3,) or (1, 3) [m], or a :class:`Transmitter`) to ``receivers`` ((n, 3) [m] or
        :class:`Receivers`).

        ``plan`` (default :meth:`plan`) says what to build; ``stages`` collects the time
        of the ``plan``, ``structures`` and ``geometric`` stages. The geometry's ``stats``
        hold the plan (``stats["plan"]``) and those times (``stats["timings_s"]``).
        """
        if isinstance(transmitters, Transmitter):
            transmitters = transmitters.position
        if isinstance(receivers, Receivers):
            receivers = receivers.positions
        tx = _check_points(transmitters, "transmitter position")
        if len(tx) != 1:
            raise RaypathError(f"PathSolver traces one transmitter per call, got {len(tx)}")
        tx = tx[0]
        rx = _check_points(receivers, "receiver positions")
        if len(rx) > MAX_RECEIVERS:
            raise RaypathError(f"at most {MAX_RECEIVERS:,} receivers per call, got {len(rx):,}")
        stages = Stages() if stages is None else stages
        if plan is None:
            with stages("plan"):
                plan = self.plan(scene, len(rx))
        build_structures(scene, plan, stages)
        n_diff = int(plan.settings.get("max_num_diffractions", self.max_num_diffractions))
        depth = min(self.max_depth, self.max_num_reflections + self.max_num_transmissions
                    + n_diff)
        stats = {"candidates": [], "pairs_validated": 0}
        out: list[tuple] = []
        with stages("structures"):
            geometry = FaceGeometry.from_scene(scene, wedges=plan.uses("wedges"))
            generator = None
            if depth > 0 and len(rx):
                pruning = plan.settings.get("pruning") or self.pruning
                generator = self.generator if pruning == self.pruning else \
                    get_generator(pruning)
                if hasattr(generator, "for_scene"):
                    generator = generator.for_scene(scene)
        with stages("geometric"):
            caster = scene.raycaster
            if self.los and len(rx):
                blocked = caster.occluded(np.broadcast_to(tx, rx.shape), rx)
                keep = np.flatnonzero(~blocked & (np.linalg.norm(rx - tx, axis=1) > 0))
                out.append((keep, np.zeros((len(keep), 0), np.int64),
                            np.zeros((len(keep), 0), np.uint8), np.zeros((len(keep), 0, 3))))
            if generator is not None:
                stats["pruning"] = generator.name        # what "auto" chose
                extra = {"max_num_diffractions": n_diff} if n_diff else {}

                def cost_check(level_sizes: list, factor: float) -> None:
                    budget.check(budget.tree_pairs(level_sizes, len(rx)), self.budget_s, factor)

                groups = generator.generate(geometry, tx, self.max_num_reflections,
                                            self.max_num_transmissions, depth,
                                            cost_check=cost_check, **extra)
                cost_check([float(len(g)) for g in groups], 1.0)
                for group in groups:
                    stats["candidates"].append(len(group))
                    group, diffracted = diffraction.split_group(group)
                    if len(group):
                        out.append(solve_group(geometry, caster, tx, rx, group, stats))
                    if len(diffracted):
                        out.append(diffraction.solve_group(
                            geometry, diffraction.WedgeArrays.from_scene(scene), caster, tx,
                            rx, diffracted.faces, diffracted.types, stats,
                            self.diffraction_lit_region))
            result = assemble(tx, rx, out, self.max_depth, stats)
        stats["max_depth"] = depth             # the order limit in force (D dropped: less)
        stats["plan"] = plan.as_dict()
        stats["timings_s"] = stages.as_dict()
        return result

    def __call__(self, scene, transmitters: npt.ArrayLike | Transmitter,
                 receivers: npt.ArrayLike | Receivers, frequency_hz: float) -> PathSet:
        """Both stages: the :class:`PathSet` at ``frequency_hz`` [Hz].

        Parameters
        ----------
        scene : Scene
            From :func:`raypath.load_scene`.
        transmitters : (3,) or (1, 3) float, or Transmitter
            The transmitter position [m] (one per call), or a :class:`Transmitter` with
            its orientation and antenna.
        receivers : (n, 3) float, or Receivers
            Receiver positions [m], or :class:`Receivers` with orientation and antenna.
        frequency_hz : float
            Carrier frequency [Hz].

        The path set's metadata hold the plan (``metadata["plan"]``), the time of each
        stage (``metadata["timings_s"]``) and the error estimates
        (``metadata["errors"]``, :func:`raypath.simulator.paths.accuracy.path_errors`).
        """
        if isinstance(transmitters, Transmitter):
            tx = transmitters
        else:
            pos = _check_points(transmitters, "transmitter position")
            if len(pos) != 1:
                raise RaypathError(f"PathSolver traces one transmitter per call, "
                                   f"got {len(pos)}")
            tx = Transmitter(tuple(pos[0]))
        rxs = receivers if isinstance(receivers, Receivers) else Receivers(
            _check_points(receivers, "receiver positions"))
        stages = Stages()
        geometry = self.trace(scene, tx.position, rxs.positions, stages=stages)
        with stages("physical"):
            paths = evaluate(scene, geometry, frequency_hz, tx, rxs, self.surface_model,
                             metadata={"solver": self.settings()},
                             diffraction_model=self.diffraction_model)
            paths.metadata["errors"] = path_errors(scene, paths, geometry.stats["max_depth"])
        paths.metadata["plan"] = geometry.stats["plan"]
        paths.metadata["timings_s"] = stages.as_dict()
        return paths


def graph_path_solver(scene, graph: VisibilityGraph | None = None, *,
                      options: GraphOptions = GraphOptions(), beam: bool = True, **solver_kwargs):
    """A :class:`PathSolver` whose candidates are pruned by the graph.

    ``graph`` defaults to the cached graph of the scene (built on first use, see
    :func:`raypath.simulator.io.visibility_cache.cached_graph`). Other keyword arguments go
    to ``PathSolver``.
    """
    if graph is None:
        graph, _ = cached_graph(scene, options)
    solver = PathSolver(pruning="beam", **solver_kwargs)
    solver.generator = GraphPruned(graph, scene, beam=beam)
    solver.pruning = "graph" if beam else "graph_only"
    return solver
