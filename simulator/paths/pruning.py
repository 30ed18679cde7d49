"""The registry of candidate generators, by pruning name (none, beam, graph, visible, auto).

Every generator yields the same path set (brute force is the reference): beam
pruning drops children outside the image-source beams, graph pruning also those
the visibility graph proves unreachable, ``visible`` the root faces the transmitter
cannot see; ``auto`` picks one per scene (:func:`resolve_pruning`).
"""

from __future__ import annotations

from raypath.simulator.errors import RaypathError
from raypath.simulator.io.files import json_compatible
from raypath.simulator.io.visibility_cache import cache_dir, graph_key
from raypath.simulator.paths.candidates import BeamPruned, BruteForce, CandidateGenerator
from raypath.simulator.paths.graph_pruning import CachedGraphPruned, RootVisibleBeam
from raypath.visibility.graph import GraphOptions


class VisibleRootPruned:
    """Beam pruning with the transmitter's exact visibility at the root, per scene
    (:class:`~raypath.simulator.paths.graph_pruning.RootVisibleBeam`). The generator of
    the last scene is kept: its visibility scene and node samples take seconds on a
    city, and every new transmitter reuses them."""

    name = "visible"
    _last: "tuple[str, RootVisibleBeam] | None" = None

    def for_scene(self, scene) -> CandidateGenerator:
        last = VisibleRootPruned._last
        if last is None or last[0] != scene.content_hash:
            VisibleRootPruned._last = last = (scene.content_hash, RootVisibleBeam(scene))
        return last[1]

    def generate(self, *args, **kwargs):
        raise RaypathError("visible pruning needs the scene: call for_scene(scene) first")


class AutoPruned:
    """The pruning :func:`resolve_pruning` chooses for each scene."""

    name = "auto"

    def for_scene(self, scene) -> CandidateGenerator:
        generator = get_generator(resolve_pruning(scene, "auto"))
        return generator.for_scene(scene) if hasattr(generator, "for_scene") else generator

    def generate(self, *args, **kwargs):
        raise RaypathError("auto pruning needs the scene: call for_scene(scene) first")


GENERATORS: dict[str, type] = {"none": BruteForce, "beam": BeamPruned,
                               "graph": CachedGraphPruned, "visible": VisibleRootPruned,
                               "auto": AutoPruned}
"""Registered candidate generators by pruning name."""


def get_generator(name: str) -> CandidateGenerator:
    """A new generator for pruning ``name``; a RaypathError listing the names otherwise."""
    try:
        return GENERATORS[name]()
    except KeyError:
        raise RaypathError(f"unknown pruning {name!r}; use one of "
                           f"{', '.join(GENERATORS)}") from None


def graph_is_cached(scene) -> bool:
    """Whether the scene's visibility graph (default options) is in the on-disk cache."""
    key = graph_key(scene.content_hash, json_compatible(GraphOptions().key()))
    return (cache_dir() / f"{key}.npz").is_file()


VISIBLE_ROOT_FACES = 500
"""With ``pruning="auto"`` and no cached graph, scenes with more faces than this use
``"visible"`` pruning (the transmitter's exact visibility at the root), others beam pruning."""


def resolve_pruning(scene, pruning: str) -> str:
    """``"auto"``: graph pruning when the scene's graph is cached, else ``"visible"`` for
    large scenes (more than :data:`VISIBLE_ROOT_FACES` faces) and beam pruning otherwise."""
    if pruning != "auto":
        return pruning
    if graph_is_cached(scene):
        return "graph"
    return "visible" if len(scene.faces) > VISIBLE_ROOT_FACES else "beam"
