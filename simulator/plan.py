"""The planner: what a request needs of its scene, what is left out, and why.

Every solver entry point asks for a :class:`Plan` before it builds anything:

- :func:`plan_paths` for the path solver, coverage maps and wideband channels (the
  mechanisms the request allows and the scene can produce, the structures they need,
  the candidate pruning, with the visibility graph's cost model);
- :func:`plan_optical` for optical impulse responses (no radio structure at all);
- :func:`plan_tunnel_run` for tunnels (analytic walls: no mesh structure at all).

A plan names the structures to build (:data:`STRUCTURES`) and those it skips, each
with its reason; :func:`build_structures` builds exactly the first, timed as the
``structures`` stage of :class:`Stages`. Results carry ``plan.as_dict()`` and the
stage times in their metadata (``metadata["plan"]``, ``metadata["timings_s"]``), and
the CLI prints and stores them (summary.json).

Visibility-graph cost model (:func:`graph_pays`): the exact graph costs
:data:`GRAPH_SECONDS_PER_PAIR` per node pair with sides (about a fifth of the squared
node count, :data:`GRAPH_PAIRS_PER_NODE2`), once per scene; each graph-pruned trace
then costs a fixed time per face plus a small fraction of the beam-pruned trace. The
graph is built when the saving over the request's transmitters exceeds the build, and
loaded whenever it is cached (its load costs milliseconds). Constants measured by
validation/graph_break_even.py (validation/README.md, "Visibility graph: break-even").
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Iterator

STRUCTURES: dict[str, str] = {
    "faces": "coplanar faces of the mesh (image method, reflection and transmission)",
    "wedges": "diffracting edges with their wedge angles",
    "embree": "Embree BVH of the triangles (ray casting, occlusion)",
    "beam_pruning": "image-source beam pruning of the candidate tree",
    "visible_roots": "the transmitter's exact visibility at the root of the tree",
    "visibility_graph": "exact face/wedge visibility graph (loaded when cached)",
    "utd": "UTD wedge-diffraction coefficients",
    "em_tables": "per-material Fresnel / slab coefficients at the request's frequencies",
    "lit_regions": "lit regions on the map plane (exact area averages)",
    "wideband_stage": "the physical stage at many frequencies (CFR, CIR)",
    "optical_estimator": "Monte-Carlo light transport (Lambertian walls)",
    "image_lattice": "exact image lattice of a flat-walled straight tunnel",
    "curved_intersectors": "analytic plane, cylinder and torus intersectors",
    "modes": "numerical waveguide modes of the cross-section",
}
"""Every structure a plan may build, with what it is."""

GRAPH_SECONDS_PER_PAIR = 1.1e-3
"""Exact visibility-graph build [s] per node pair left by the side rules, 2 workers
(median of five scenes, 3.6e-4 to 1.6e-3; validation/graph_break_even.py)."""
GRAPH_PAIRS_PER_NODE2 = 0.22
"""Node pairs left by the side rules over (faces + wedges)^2 (0.11-0.23 measured)."""
GRAPH_FIXED_S_PER_FACE = 2.0e-3
"""Fixed cost of a graph-pruned trace over a beam-pruned one [s] per face (the
transmitter's exact visibility at the root), whatever the depth: why the graph loses
at depths 1 and 2 (a graph trace at depth 1 takes 2.1 ms per face, a beam trace
0.13 ms per face plus 4 ms)."""
GRAPH_TRACE_RATIO = 0.05
"""Candidates left by graph pruning over those of beam pruning (0.04-0.09 at depths 3
and 4); each costs the same per receiver."""
BEAM_SECONDS_PER_PAIR = 1.74e-7
"""Beam-pruned geometric stage [s] per (candidate, receiver) pair (least squares over
the 19 timed rows of validation/graph_break_even.py, relative weights)."""
GRAPH_MARGIN = 2.0
"""The graph is built only when it saves this many times its estimated build (the
build per pair varies 4x between scenes)."""
GRAPH_MAX_BUILD_S = 600.0
"""The planner never builds a graph estimated to take longer [s]: build it once with
``raypath visibility`` and it is used from the cache."""


@dataclass(frozen=True)
class Plan:
    """What one request builds and computes, and what it leaves out.

    Attributes
    ----------
    kind : str
        ``"paths"``, ``"coverage"``, ``"wideband"``, ``"optical"`` or ``"tunnel"``.
    solver : str
        The solver or method that runs (``"image method, beam pruning"``, ...).
    mechanisms : tuple of str
        Interactions that can occur: ``LOS``, ``R``, ``T``, ``D``, ``diffuse``, ``curved``.
    structures : tuple of str
        Structures built (keys of :data:`STRUCTURES`), in build order.
    skipped : tuple of (str, str)
        Structures left out, each with the reason.
    reasons : tuple of str
        Why the solver, the pruning and the mechanisms are what they are.
    settings : dict
        Values the plan decided that the run must use (e.g. ``pruning``,
        ``max_num_diffractions``).
    estimates : dict
        The cost model's numbers behind the decisions (seconds, counts).
    """

    kind: str
    solver: str
    mechanisms: tuple[str, ...]
    structures: tuple[str, ...]
    skipped: tuple[tuple[str, str], ...]
    reasons: tuple[str, ...] = ()
    settings: dict[str, Any] = field(default_factory=dict)
    estimates: dict[str, Any] = field(default_factory=dict)

    def uses(self, structure: str) -> bool:
        """Whether the plan builds ``structure`` (a key of :data:`STRUCTURES`)."""
        if structure not in STRUCTURES:
            raise KeyError(f"unknown structure {structure!r}")
        return structure in self.structures

    def skipped_dict(self) -> dict[str, str]:
        """``{structure: reason}`` of the structures left out."""
        return dict(self.skipped)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: what result metadata and summary.json hold."""
        return {"kind": self.kind, "solver": self.solver, "mechanisms": list(self.mechanisms),
                "used": list(self.structures), "skipped": dict(self.skipped),
                "reasons": list(self.reasons), "settings": dict(self.settings),
                "estimates": dict(self.estimates)}

    def describe(self) -> str:
        """One line for a command's summary."""
        mech = "+".join(self.mechanisms) or "none"
        return (f"plan: {self.solver}; mechanisms {mech}; built {', '.join(self.structures)}; "
                f"skipped {', '.join(name for name, _ in self.skipped) or 'nothing'}")


def _plan(kind: str, solver: str, mechanisms, structures, reasons, skip_reasons: dict,
          settings=None, estimates=None) -> Plan:
    """A plan whose skipped structures are every known one not built, with its reason."""
    structures = tuple(dict.fromkeys(structures))
    skipped = tuple((name, skip_reasons.get(name, f"not used by {kind} runs"))
                    for name in STRUCTURES if name not in structures)
    return Plan(kind, solver, tuple(mechanisms), structures, skipped, tuple(reasons),
                dict(settings or {}), dict(estimates or {}))


class Stages:
    """Wall time [s] per stage of a run: ``load``, ``plan``, ``structures``,
    ``geometric``, ``physical``, ``output`` (others allowed), accumulated."""

    ORDER = ("load", "plan", "structures", "geometric", "physical", "output")

    def __init__(self, **seconds: float) -> None:
        self.seconds: dict[str, float] = {k: float(v) for k, v in seconds.items()}

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(name, time.perf_counter() - t0)

    def add(self, name: str, seconds: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + float(seconds)

    def as_dict(self) -> dict[str, float]:
        names = [n for n in self.ORDER if n in self.seconds]
        names += sorted(n for n in self.seconds if n not in self.ORDER)
        return {n: round(self.seconds[n], 6) for n in names}


# ------------------------------------------------------------------ radio paths
def _scene_has_wedges(scene) -> bool:
    return len(scene.wedges) > 0


_BRANCHING: dict = {}
"""Measured tree statistics by scene content hash: measured once per scene and process."""


def graph_build_seconds(num_faces: int, num_wedges: int) -> float:
    """Estimated exact visibility-graph build [s] (2 workers), from the node count."""
    nodes = num_faces + num_wedges
    return GRAPH_SECONDS_PER_PAIR * GRAPH_PAIRS_PER_NODE2 * nodes * nodes


def graph_pays(scene, orders: tuple[int, int, int, int], n_transmitters: int,
               n_receivers: int, cached: bool = False) -> tuple[bool, dict[str, float]]:
    """Whether building the visibility graph costs less than it saves over
    ``n_transmitters`` traces to ``n_receivers`` each, and the numbers behind it;
    ``orders`` are (reflections, transmissions, diffractions, depth); a ``cached``
    graph costs nothing to build, but still its fixed cost per trace.

    Per transmitter the beam-pruned trace takes about :data:`BEAM_SECONDS_PER_PAIR` per
    (candidate, receiver) pair, with the candidates of the a-priori tree size of
    :mod:`raypath.simulator.paths.cost_model`; graph pruning takes a fixed
    :data:`GRAPH_FIXED_S_PER_FACE` per face plus :data:`GRAPH_TRACE_RATIO` of that. The
    tree size is only measured when the build is affordable (at most
    :data:`GRAPH_MAX_BUILD_S`), since measuring casts rays.
    """
    from raypath.simulator.paths.cost_model import level_sizes, measure_branching

    n_faces = len(scene.faces)
    # the graph's nodes include the wedges; estimated (about 2 per face on the shipped
    # and generated scenes) when they are not built, so that planning builds nothing
    n_wedges = len(scene.__dict__["wedges"]) if "wedges" in scene.__dict__ else 2 * n_faces
    build_s = 0.0 if cached else graph_build_seconds(n_faces, n_wedges)
    out = {"graph_build_s": build_s}
    if build_s > GRAPH_MAX_BUILD_S or orders[3] < 1 or n_faces == 0:
        return False, out
    branching = _BRANCHING.get(scene.content_hash)
    if branching is None:
        branching = _BRANCHING[scene.content_hash] = measure_branching(scene)
        while len(_BRANCHING) > 64:
            _BRANCHING.pop(next(iter(_BRANCHING)))
    sizes = level_sizes(branching, *orders)
    beam_s = BEAM_SECONDS_PER_PAIR * sum(sizes) * max(n_receivers, 1)
    graph_s = GRAPH_FIXED_S_PER_FACE * n_faces + GRAPH_TRACE_RATIO * beam_s
    saving_s = (beam_s - graph_s) * n_transmitters
    out.update(beam_trace_s=beam_s, graph_trace_s=graph_s, graph_saving_s=saving_s)
    return saving_s > GRAPH_MARGIN * build_s, out


def plan_paths(scene, solver, *, kind: str = "paths", n_transmitters: int = 1,
               n_receivers: int = 1, n_frequencies: int = 1, pruning: str | None = None,
               cell_average: str = "points") -> Plan:
    """The plan of a path-solver, coverage or wideband request.

    Parameters
    ----------
    scene : Scene
    solver : PathSolver
        Its orders, mechanisms and pruning (``pruning`` overrides the last: the
        coverage solver keeps its own).
    kind : {"paths", "coverage", "wideband", "radar"}
    n_transmitters, n_receivers : int
        What the request traces (the graph's cost model weighs them).
    n_frequencies : int
        Frequencies of the physical stage (more than one: the wideband stage).
    cell_average : str
        Coverage maps: ``"area"`` builds lit regions.
    """
    from raypath.simulator.paths.pruning import VISIBLE_ROOT_FACES, graph_is_cached

    pruning = solver.pruning if pruning is None else pruning
    reasons: list[str] = []
    skip: dict[str, str] = {}
    mechanisms = ["LOS"] if solver.los else []
    if solver.max_num_reflections and solver.max_depth:
        mechanisms.append("R")
    if solver.max_num_transmissions and solver.max_depth:
        mechanisms.append("T")
    n_diff = solver.max_num_diffractions if solver.max_depth else 0
    structures = ["faces", "embree"]
    if n_diff and not _scene_has_wedges(scene):
        reasons.append("diffraction requested but the scene has no diffracting edge: "
                       "no D paths")
        skip.update(utd="the scene has no diffracting edge")
        n_diff = 0
    elif n_diff:
        mechanisms.append("D")
        structures += ["wedges", "utd"]
    else:
        skip.update(wedges="no diffraction requested", utd="no diffraction requested")
    interactions = solver.max_depth > 0 and len(mechanisms) > int(solver.los)
    estimates: dict[str, Any] = {}
    used_pruning = None
    if not interactions:
        reasons.append("line of sight only: no candidate tree")
        skip.update(beam_pruning="no interactions requested",
                    visibility_graph="no interactions requested",
                    visible_roots="no interactions requested")
    elif pruning == "auto":
        cached = graph_is_cached(scene)
        orders = (solver.max_num_reflections, solver.max_num_transmissions, n_diff,
                  solver.max_depth)
        pays, estimates = graph_pays(scene, orders, n_transmitters, n_receivers, cached)
        if "graph_saving_s" in estimates:
            how = (f"{'cached' if cached else 'build'} ~{estimates['graph_build_s']:.3g} s, "
                   f"saves ~{estimates['graph_saving_s']:.3g} s over {n_transmitters} "
                   f"transmitter(s)")
        else:
            how = (f"build ~{estimates['graph_build_s']:.3g} s is over {GRAPH_MAX_BUILD_S:g} s;"
                   f" build it once with raypath visibility")
        if pays:
            used_pruning = "graph"
            reasons.append(f"pruning auto: the visibility graph pays ({how})")
        else:
            # the transmitter's exact visibility at the root costs about as much as the
            # graph's fixed cost per face: on large scenes it pays from depth 2 (it
            # prunes whole subtrees), never at depth 1 (etoile: 60 s against 4 s)
            used_pruning = ("visible" if len(scene.faces) > VISIBLE_ROOT_FACES
                            and solver.max_depth >= 2 else "beam")
            reasons.append(f"pruning auto: {used_pruning}; the visibility graph does not "
                           f"pay ({how})")
            if len(scene.faces) > VISIBLE_ROOT_FACES and used_pruning == "beam":
                skip["visible_roots"] = "depth 1: the root's exact visibility costs more " \
                    "than the faces it removes"
            skip["visibility_graph"] = f"does not pay for this request ({how})"
    else:
        used_pruning = pruning
        reasons.append(f"pruning {pruning!r} as requested")
    if used_pruning in ("beam", "graph", "visible"):
        structures.append("beam_pruning")
    if used_pruning == "visible":
        structures.append("visible_roots")
    if used_pruning in ("graph", "graph_only"):
        structures += ["wedges", "visibility_graph"]
    if used_pruning == "none":
        skip.update(beam_pruning="brute force requested")
    skip.setdefault("visibility_graph", f"pruning {used_pruning!r}")
    skip.setdefault("visible_roots", f"pruning {used_pruning!r}")
    skip.setdefault("beam_pruning", f"pruning {used_pruning!r}")
    structures.append("em_tables")
    if kind == "coverage" and cell_average == "area":
        structures.append("lit_regions")
    else:
        skip["lit_regions"] = ("point or adaptive cell sampling" if kind == "coverage"
                               else "not a coverage map")
    if n_frequencies > 1:
        structures.append("wideband_stage")
    else:
        skip["wideband_stage"] = "one frequency"
    skip["optical_estimator"] = "not an optical run"
    for name in ("image_lattice", "curved_intersectors", "modes"):
        skip[name] = "not a tunnel"
    solver_name = "image method" + (f", {used_pruning} pruning" if used_pruning else "")
    if "D" in mechanisms:
        solver_name += ", Keller-point diffraction"
    settings = {"pruning": used_pruning, "max_num_diffractions": n_diff}
    return _plan(kind, solver_name, mechanisms, structures, reasons, skip, settings, estimates)


def build_structures(scene, plan: Plan, stages: Stages | None = None) -> None:
    """Build the plan's scene structures (faces, wedges, Embree), timed as the
    ``structures`` stage; the others are built by the stage that uses them."""
    builders = {"faces": lambda: scene.faces, "wedges": lambda: scene.wedges,
                "embree": lambda: scene.raycaster}
    with (stages("structures") if stages is not None else _nothing()):
        for name in plan.structures:
            if name in builders:
                builders[name]()


@contextmanager
def _nothing() -> Iterator[None]:
    yield


# ------------------------------------------------------------------ optics
def plan_optical(method: str, bounces: int) -> Plan:
    """The plan of an optical impulse-response run (``method`` ``"receiver"`` or
    ``"emitter"``, orders 0..``bounces``)."""
    mechanisms = ["LOS"] + (["diffuse"] if bounces else [])
    reasons = [f"Monte Carlo from the {method}s, orders 0..{bounces}; order 0 exact"]
    radio = "optical transport: Lambertian reflectance, no radio physics"
    skip = {name: radio for name in ("wedges", "utd", "em_tables", "beam_pruning",
                                     "visible_roots", "visibility_graph", "lit_regions",
                                     "wideband_stage")}
    skip["visibility_graph"] = "Monte-Carlo rays need no visibility graph"
    for name in ("image_lattice", "curved_intersectors", "modes"):
        skip[name] = "not a tunnel"
    return _plan("optical", f"Monte Carlo ({method} method)", mechanisms,
                 ["faces", "embree", "optical_estimator"], reasons, skip)


# ------------------------------------------------------------------ tunnels
def plan_tunnel_run(tunnel_plan, n_frequencies: int = 1) -> Plan:
    """The plan of a tunnel run from its method choice
    (:class:`raypath.simulator.tunnel.method.TunnelPlan`)."""
    method = tunnel_plan.method
    mesh = "analytic walls: no mesh, Embree or faces"
    skip = {"faces": mesh, "embree": mesh, "wedges": "smooth walls: no edges",
            "utd": "smooth walls: no edges",
            "visibility_graph": "every wall of a tunnel sees every other",
            "beam_pruning": "no candidate tree", "visible_roots": "no candidate tree",
            "lit_regions": "not a coverage map", "optical_estimator": "not an optical run"}
    structures = ["em_tables"]
    if method == "image" or tunnel_plan.near_zone == "image":
        structures.append("image_lattice")
    if method in ("rays", "hybrid") and tunnel_plan.near_zone != "image":
        structures.append("curved_intersectors")
    if method == "hybrid":
        structures.append("modes")
    else:
        skip["modes"] = "receivers within the transition distance" if method == "rays" \
            else "the image method is exact at every distance"
    if n_frequencies > 1:
        structures.append("wideband_stage")
    else:
        skip["wideband_stage"] = "one frequency"
    mechanisms = ["LOS", "R"] + (["curved"] if method != "image" else [])
    solver = {"image": "tunnel image method", "rays": "tunnel ray launching",
              "hybrid": f"tunnel hybrid ({tunnel_plan.near_zone or 'rays'} then modes)"}[method]
    settings = {k: v for k, v in tunnel_plan.to_dict().items() if k not in ("reason",)}
    return _plan("tunnel", solver, mechanisms, structures, [tunnel_plan.reason], skip,
                 settings)
