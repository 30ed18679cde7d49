"""Small scene builders (boxes, quads, a street of blocks) for tests and references."""

from __future__ import annotations

import numpy as np

from raypath.physics.materials import get_material
from raypath.simulator.scene.model import MeshObject, build_scene
from raypath.simulator.scene.shapes import box_mesh


def grid_plane(n: int, size: float = 1.0, z: float = 0.0):
    """An n x n grid of squares in the plane z, each split into two triangles (normals +z)."""
    xs = np.linspace(0.0, size, n + 1)
    vx, vy = np.meshgrid(xs, xs, indexing="ij")
    v = np.stack([vx.ravel(), vy.ravel(), np.full(vx.size, z)], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    t = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, t


def subdivided_box(n: int, lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0)):
    """An axis-aligned box whose sides are n x n grids (outward normals)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pv, pt = grid_plane(n)
    verts, tris, off = [], [], 0
    # map the unit grid to each side with an outward winding
    for axis in range(3):
        for side, value in ((0, 0.0), (1, 1.0)):
            u, w = [a for a in range(3) if a != axis]
            q = np.zeros_like(pv)
            q[:, u], q[:, w], q[:, axis] = pv[:, 0], pv[:, 1], value
            normal_sign = np.cross(np.eye(3)[u], np.eye(3)[w])[axis]
            outward = 1 if side == 1 else -1
            t = pt if normal_sign == outward else pt[:, [0, 2, 1]]
            verts.append(lo + q * (hi - lo))
            tris.append(t + off)
            off += len(q)
    return np.concatenate(verts), np.concatenate(tris)


def scene_of(*parts, material="itu_concrete", name="test", **kw):
    """A scene from (vertices, triangles) pairs, one object each."""
    objs = [MeshObject(name=f"o{k}", vertices=np.asarray(v, float), triangles=np.asarray(t),
                       material=get_material(material)) for k, (v, t) in enumerate(parts)]
    return build_scene(name, objs, **kw)


def box(lo, hi, **kw):
    return box_mesh(np.asarray(lo, float), np.asarray(hi, float), **kw)


def street_scene():
    """Two blocks on a ground slab: shadows, reflections, footprint boundaries, diffracting edges."""
    objs = [MeshObject("g", *box_mesh(np.array([-40.0, -40.0, -1.0]), np.array([40.0, 40.0, 0.0])),
                       get_material("itu_concrete"))]
    for i, (lo, hi) in enumerate((([-15.0, 4.0, 0.0], [5.0, 14.0, 12.0]),
                                  ([0.0, -16.0, 0.0], [18.0, -5.0, 9.0]))):
        objs.append(MeshObject(f"b{i}", *box_mesh(np.array(lo), np.array(hi)),
                               get_material("itu_brick")))
    return build_scene("street", objs)


def cut_out(scene, lo, hi, name: str | None = None):
    """The triangles of ``scene`` whose centroid lies in the horizontal box
    ``lo``-``hi`` (x, y) [m], one object per source object, same materials."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    centre = scene.corners.mean(axis=1)[:, :2]
    inside = np.all((centre >= lo) & (centre <= hi), axis=1)
    objs = []
    for k, obj in enumerate(scene.object_names):
        tris = scene.triangles[inside & (scene.triangle_object == k)]
        if not len(tris):
            continue
        used, local = np.unique(tris, return_inverse=True)
        mat = scene.materials[int(scene.triangle_material[inside & (scene.triangle_object == k)][0])]
        objs.append(MeshObject(obj, scene.vertices[used], local.reshape(-1, 3), mat))
    return build_scene(name or f"{scene.name}_cut", objs)


def tiled(scene, nx: int, ny: int, name: str | None = None):
    """``nx`` x ``ny`` copies of ``scene`` side by side in x and y (each shifted by the
    scene's footprint): a synthetic city of ``nx ny`` times the triangles."""
    lo, hi = scene.bounds
    step = hi[:2] - lo[:2]
    objs = []
    for i in range(nx):
        for j in range(ny):
            shift = np.array([i * step[0], j * step[1], 0.0])
            for k, obj in enumerate(scene.object_names):
                sel = scene.triangle_object == k
                tris = scene.triangles[sel]
                if not len(tris):
                    continue
                used, local = np.unique(tris, return_inverse=True)
                mat = scene.materials[int(scene.triangle_material[sel][0])]
                objs.append(MeshObject(f"{obj}_{i}_{j}", scene.vertices[used] + shift,
                                       local.reshape(-1, 3), mat))
    return build_scene(name or f"{scene.name}_{nx}x{ny}", objs)
