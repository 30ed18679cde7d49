"""On-disk storage of visibility graphs: npz files keyed by scene content and build options.

A graph file holds the arc arrays of :class:`raypath.visibility.graph.VisibilityGraph` plus a
JSON header (format version, scene content hash, build options, statistics). The
cache (:func:`cached_graph`) names files by a key derived from the scene's content
hash and ``GraphOptions.key()``, so a changed scene or changed options never load a
stale graph; files are written atomically. :func:`graph_json` is the export for
independent checking (schema in the docstring).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path

import numpy as np

from raypath.simulator.errors import RaypathError
from raypath.simulator.io.files import json_compatible, write_atomic
from raypath.visibility.graph import GRAPH_FORMAT, GraphOptions, VisibilityGraph, build_graph

CACHE_ENV = "RAYPATH_CACHE_DIR"
"""Environment variable naming the cache folder (default ``~/.cache/raypath``)."""
_ARRAYS = ("src", "dst", "src_side", "dst_side", "status", "witness")


class GraphFileError(RaypathError):
    """A graph file that cannot be read (missing, corrupt, or another format version)."""


def cache_dir() -> Path:
    base = os.environ.get(CACHE_ENV)
    root = Path(base) if base else Path.home() / ".cache" / "raypath"
    return root / "visibility"


def graph_key(content_hash: str, options: dict) -> str:
    """Cache key: SHA-256 of the scene content hash and the build options (hex, 24 chars)."""
    text = json.dumps({"scene": content_hash, "options": options}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def graph_bytes(graph: VisibilityGraph) -> bytes:
    header = {"format": GRAPH_FORMAT, "num_faces": graph.num_faces,
              "num_wedges": graph.num_wedges, "content_hash": graph.content_hash,
              "options": graph.options, "stats": graph.stats}
    buf = io.BytesIO()
    np.savez_compressed(buf, header=np.frombuffer(json.dumps(json_compatible(header)).encode(),
                                                  dtype=np.uint8),
                        **{k: getattr(graph, k) for k in _ARRAYS})
    return buf.getvalue()


def save_graph(graph: VisibilityGraph, path: str | os.PathLike) -> Path:
    """Write a graph to ``path`` (npz) atomically."""
    path = Path(path)
    write_atomic(path, graph_bytes(graph))
    return path


def load_graph(path: str | os.PathLike) -> VisibilityGraph:
    """Read a graph written by :func:`save_graph`.

    Raises
    ------
    GraphFileError
        Missing or unreadable file, or a different format version.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(bytes(data["header"]).decode())
            arrays = {k: data[k] for k in _ARRAYS}
    except (OSError, ValueError, KeyError) as exc:
        raise GraphFileError(f"cannot read visibility graph {path}: {exc}") from None
    if header.get("format") != GRAPH_FORMAT:
        raise GraphFileError(f"{path}: graph format {header.get('format')!r}, "
                             f"this raypath reads format {GRAPH_FORMAT}")
    return VisibilityGraph(num_faces=int(header["num_faces"]), num_wedges=int(header["num_wedges"]),
                           src=arrays["src"].astype(np.int64), dst=arrays["dst"].astype(np.int64),
                           src_side=arrays["src_side"].astype(np.int8),
                           dst_side=arrays["dst_side"].astype(np.int8),
                           status=arrays["status"].astype(np.uint8),
                           witness=arrays["witness"].astype(np.float64), stats=header["stats"],
                           content_hash=header["content_hash"], options=header["options"])


def graph_matches(graph: VisibilityGraph, scene, options: GraphOptions) -> bool:
    return (graph.content_hash == scene.content_hash and graph.options == json_compatible(
        options.key()) and graph.num_faces == len(scene.faces)
        and graph.num_wedges == len(scene.wedges))


def cached_graph(scene, options: GraphOptions = GraphOptions(), *, folder: Path | None = None,
                 use_cache: bool = True, progress=None) -> tuple[VisibilityGraph, bool]:
    """The scene's graph from the cache, or built and stored there.

    Returns ``(graph, loaded)``; ``loaded`` is True when it came from the cache.
    """
    folder = Path(folder) if folder is not None else cache_dir()
    path = folder / f"{graph_key(scene.content_hash, json_compatible(options.key()))}.npz"
    if use_cache and path.is_file():
        try:
            graph = load_graph(path)
            if graph_matches(graph, scene, options):
                return graph, True
        except GraphFileError:
            pass  # unreadable cache entry: rebuild and overwrite
    graph = build_graph(scene, options, progress=progress)
    if use_cache:
        save_graph(graph, path)
    return graph, False


def graph_json(scene, graph: VisibilityGraph) -> dict:
    """Export for independent checking.

    ``{"nodes": [{"id", "kind": "face"|"wedge", "triangles": [...], "segment":
    [[x, y, z], [x, y, z]] (wedges)}], "arcs": [{"a", "b", "side_a", "side_b", "type",
    "status", "witness": [[x, y, z], [x, y, z]] or null}], "stats": {...}}``.
    Triangle indices refer to the scene file's triangles in file order
    (``Scene.source_triangle``); a wedge's triangles are those of its two faces that
    contain the edge. Sides are +1/-1 (face normal side) and 0 for wedges.
    """
    F = graph.num_faces
    faces, wedges = scene.faces, scene.wedges
    src_tri = scene.source_triangle
    nodes = []
    for f in range(F):
        nodes.append({"id": f, "kind": "face",
                      "triangles": sorted(int(src_tri[t]) for t in faces.triangles[f])})
    for w in range(graph.num_wedges):
        tris = _edge_triangles(scene, w)
        nodes.append({"id": F + w, "kind": "wedge", "triangles": sorted(int(src_tri[t]) for t in tris),
                      "segment": [wedges.start[w].tolist(), wedges.end[w].tolist()]})
    types = graph.arc_type
    arcs = []
    for k in range(graph.num_arcs):
        arcs.append({"a": int(graph.src[k]), "b": int(graph.dst[k]),
                     "side_a": int(graph.src_side[k]), "side_b": int(graph.dst_side[k]),
                     "type": str(types[k]), "status": "visible" if graph.status[k] == 0 else "uncertain",
                     "witness": graph.witness[k].tolist() if graph.status[k] == 0 else None})
    return json_compatible({"nodes": nodes, "arcs": arcs,
                            "stats": {**graph.stats, "content_hash": graph.content_hash}})


def _edge_triangles(scene, w: int) -> list[int]:
    """Triangles of the wedge's faces that have an edge on the wedge's segment."""
    wedges = scene.wedges
    s, e = wedges.start[w], wedges.end[w]
    d = (e - s) / max(float(np.linalg.norm(e - s)), 1e-300)
    tol = 1e-9 * scene.scale
    out = []
    for f in {int(wedges.face0[w]), int(wedges.facen[w])}:
        for t in scene.faces.triangles[f]:
            c = scene.vertices[scene.triangles[t]]
            rel = c - s
            off = np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)
            if np.sum(off <= tol) >= 2:
                out.append(int(t))
    return out


def write_graph_json(scene, graph: VisibilityGraph, path: str | os.PathLike) -> Path:
    path = Path(path)
    write_atomic(path, json.dumps(graph_json(scene, graph)).encode())
    return path
