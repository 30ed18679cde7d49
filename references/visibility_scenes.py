"""Scenes built to test visibility, and independent checks of a visibility graph.

Checks are independent of the graph builder: witnesses are re-checked with the
brute-force float64 numpy ray caster (not Embree, which the builder uses), and
losslessness is checked by dense random sampling of segments between every pair
of nodes with fresh random points.
"""

from __future__ import annotations

import numpy as np

from raypath.simulator.scene.shapes import quad_mesh
from raypath.visibility.raycast import RayCaster
from references.scene_builders import box, scene_of


def boxes_in_room():
    """A 10 x 8 x 3 m room (open walls, normals inward) with three boxes on the floor."""
    room = box([0, 0, 0], [10, 8, 3], inward=True)
    return scene_of(room, box([2, 2, 0], [3, 3, 1]), box([6, 1, 0], [7.5, 2, 2]),
                    box([4, 5, 0.5], [5, 6.5, 1.5]), name="boxes_in_room")


def wall_with_window(window: float = 0.2):
    """Two parallel 4 x 3 m plates 4 m apart with a wall between them that has a
    square window of side ``window`` [m] (the wall is four quads around the hole)."""
    h = window / 2
    cx, cz = 2.0, 1.5
    x0, x1, z0, z1 = cx - h, cx + h, cz - h, cz + h
    parts = [quad_mesh(np.array(q, float)) for q in (
        [[0, 0, 0], [4, 0, 0], [4, 0, z0], [0, 0, z0]],
        [[0, 0, z1], [4, 0, z1], [4, 0, 3], [0, 0, 3]],
        [[0, 0, z0], [x0, 0, z0], [x0, 0, z1], [0, 0, z1]],
        [[x1, 0, z0], [4, 0, z0], [4, 0, z1], [x1, 0, z1]])]
    a = quad_mesh(np.array([[0, -2, 0], [4, -2, 0], [4, -2, 3], [0, -2, 3]], float))
    b = quad_mesh(np.array([[0, 2, 0], [0, 2, 3], [4, 2, 3], [4, 2, 0]], float))
    return scene_of(a, b, *parts, name="window")


def slit(gap: float = 1e-4, height: float = 0.3137):
    """Two plates separated by a screen made of two walls with a slit of ``gap`` [m]
    whose centre line is at ``height`` [m] (off the plates' mid-height, so that
    symmetric sample points do not find it by luck)."""
    a = quad_mesh(np.array([[0, -1, 0], [2, -1, 0], [2, -1, 1], [0, -1, 1]], float))
    b = quad_mesh(np.array([[0, 1, 0], [0, 1, 1], [2, 1, 1], [2, 1, 0]], float))
    g = gap / 2
    lower = quad_mesh(np.array([[-1, 0, -1], [3, 0, -1], [3, 0, height - g], [-1, 0, height - g]],
                               float))
    upper = quad_mesh(np.array([[-1, 0, height + g], [3, 0, height + g], [3, 0, 2],
                                [-1, 0, 2]], float))
    return scene_of(a, b, lower, upper, name="slit")


def closed_slit(gap: float = 1e-4):
    """As :func:`slit`, but the two walls overlap by ``gap``: no free segment at all."""
    return slit(-gap)


def nearly_coplanar(angle: float = 1e-6):
    """Two unit plates side by side, the second tilted by ``angle`` [rad] about their
    common edge, plus an exactly coplanar third plate."""
    a = quad_mesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float))
    c, s = np.cos(angle), np.sin(angle)
    b = quad_mesh(np.array([[1, 0, 0], [1 + c, 0, s], [1 + c, 1, s], [1, 1, 0]], float))
    e = quad_mesh(np.array([[-2, 0, 0], [-1, 0, 0], [-1, 1, 0], [-2, 1, 0]], float))
    return scene_of(a, b, e, name="nearly_coplanar")


def crossing_planes():
    """Two plates whose planes cut each other's interiors (an X seen from the side),
    and a third plate cutting through both."""
    a = quad_mesh(np.array([[0, -1, -1], [0, 1, -1], [0, 1, 1], [0, -1, 1]], float) + [0, 0, 0])
    b = quad_mesh(np.array([[-1, 0.5, -1], [1, -0.5, -1], [1, -0.5, 1], [-1, 0.5, 1]], float))
    c = quad_mesh(np.array([[-1, -1, 0.2], [1, -1, -0.2], [1, 1, -0.2], [-1, 1, 0.2]], float))
    return scene_of(a, b, c, name="crossing")


def occluder_cluster(n: int = 40, seed: int = 3):
    """Two plates with a dense cloud of small cubes between them."""
    rng = np.random.default_rng(seed)
    a = quad_mesh(np.array([[0, 0, 0], [2, 0, 0], [2, 0, 2], [0, 0, 2]], float))
    b = quad_mesh(np.array([[0, 3, 0], [0, 3, 2], [2, 3, 2], [2, 3, 0]], float))
    cubes = []
    for c in rng.uniform([0.1, 0.8, 0.1], [1.9, 2.2, 1.9], (n, 3)):
        cubes.append(box(c - 0.08, c + 0.08))
    return scene_of(a, b, *cubes, name="cluster")


def random_triangles(n: int = 40, seed: int = 11):
    """A soup of ``n`` random triangles in a 4 m cube (open surfaces, both sides free)."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 4, (n, 3))
    corners = centres[:, None, :] + rng.normal(0, 0.6, (n, 3, 3))
    return scene_of(*[(c, np.array([[0, 1, 2]])) for c in corners], name="soup")


def office_floor(rooms_x: int = 4, rooms_y: int = 2, desks: bool = True):
    """An office floor: a corridor between two rows of rooms, 0.1 m thick walls with
    door openings (walls are boxes), floor and ceiling slabs, a desk per room.

    The default (4 x 2 rooms) has about 1,000 triangles.
    """
    W, D, H, t = 5.0, 4.0, 3.0, 0.1
    corridor = 2.0
    width = rooms_x * W
    depth = 2 * D + corridor
    parts = [box([0, 0, -0.2], [width, depth, 0]), box([0, 0, H], [width, depth, H + 0.2])]

    def wall_x(x0, x1, y, door=None):   # a wall along x at y, with an optional door span
        spans = [(x0, x1)] if door is None else [(x0, door[0]), (door[1], x1)]
        for a, b in spans:
            if b - a > 1e-9:
                parts.append(box([a, y - t / 2, 0], [b, y + t / 2, H]))
        if door is not None:
            parts.append(box([door[0], y - t / 2, 2.1], [door[1], y + t / 2, H]))  # lintel

    def wall_y(y0, y1, x):
        parts.append(box([x - t / 2, y0, 0], [x + t / 2, y1, H]))

    for row, (y_out, y_in) in enumerate(((0.0, D), (depth, D + corridor))):
        wall_x(0, width, y_out)
        for i in range(rooms_x):
            x0 = i * W
            wall_x(x0 + t / 2, x0 + W - t / 2, y_in, door=(x0 + 1.0, x0 + 1.9))
            lo, hi = (y_out, y_in) if row == 0 else (y_in, y_out)
            wall_y(lo, hi, x0 + t / 2 if i == 0 else x0)
            if desks:
                parts.append(box([x0 + 2.0, lo + 1.2, 0], [x0 + 3.6, lo + 2.0, 0.75]))
        wall_y(*( (y_out, y_in) if row == 0 else (y_in, y_out)), width - t / 2)
    return scene_of(*parts, name="office_floor")


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def triangular_prism(length: float, width: float):
    """A closed, outward-wound prism of length ``length`` along z [m] on an equilateral
    triangle of side ``width`` [m], centred at the origin: (vertices, triangles)."""
    ang = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
    ring = width / np.sqrt(3) * np.stack([np.cos(ang), np.sin(ang)], 1)
    v = np.concatenate([np.c_[ring, np.full(3, -length / 2)], np.c_[ring, np.full(3, length / 2)]])
    t = [[0, 2, 1], [3, 4, 5]]                          # bottom (-z), top (+z)
    for i in range(3):
        j = (i + 1) % 3
        t += [[i, j, j + 3], [i, j + 3, i + 3]]
    return v, np.array(t)


def pencils(n: int = 3, width: float = 0.1, length: float = 4.0, seed: int = 5):
    """Closed pencil-like prisms, ``n`` of them (square boxes, every third one
    triangular), ``width`` x ``length`` [m], randomly turned and placed in a 4 m cube:
    their faces see each other from inside across convex edges."""
    rng = np.random.default_rng(seed)
    parts = []
    for k in range(n):
        if k % 3 == 2:
            v, t = triangular_prism(length, width)
        else:
            v, t = box([-width / 2, -width / 2, -length / 2], [width / 2, width / 2, length / 2])
        rot = _rotation(rng.normal(size=3), rng.uniform(0, np.pi))
        parts.append((v @ rot.T + rng.uniform(-2, 2, 3), t))
    return scene_of(*parts, name="pencils")


# ------------------------------------------------------------------ checks
def numpy_caster(scene) -> RayCaster:
    """The brute-force float64 ray caster (independent of Embree)."""
    return RayCaster(scene.vertices, scene.triangles, scene.faces.triangle_face, backend="numpy")


def check_witnesses(scene, graph, caster=None) -> int:
    """Every witnessed arc: its segment starts on src, ends on dst, sides right, free.

    Returns the number of witnesses checked; raises AssertionError otherwise.
    """
    caster = caster or numpy_caster(scene)
    F = graph.num_faces
    idx = np.flatnonzero(graph.has_witness)
    w = graph.witness[idx]
    p, q = w[:, 0], w[:, 1]
    tol = 1e-7 * scene.scale
    for node, side, x, y in ((graph.src[idx], graph.src_side[idx], p, q),
                             (graph.dst[idx], graph.dst_side[idx], q, p)):
        face = node < F
        f = np.where(face, node, 0)
        dist = np.einsum("ij,ij->i", x, scene.faces.normal[f]) - scene.faces.offset[f]
        assert np.all(np.abs(dist[face]) < tol), "witness end off its face plane"
        other = (np.einsum("ij,ij->i", y, scene.faces.normal[f]) - scene.faces.offset[f]) * side
        assert np.all(other[face] > 0), "witness leaves a face from the wrong side"
        wi = np.where(face, 0, node - F)
        if len(scene.wedges):
            s, e = scene.wedges.start[wi], scene.wedges.end[wi]
            u = e - s
            t = np.einsum("ij,ij->i", x - s, u) / np.einsum("ij,ij->i", u, u)
            off = np.linalg.norm(s + t[:, None] * u - x, axis=1)
            assert np.all(off[~face] < tol) and np.all((t[~face] > -1e-9) & (t[~face] < 1 + 1e-9))
    fa = np.where(graph.src[idx] < F, graph.src[idx], -1)
    fb = np.where(graph.dst[idx] < F, graph.dst[idx], -1)
    blocked = caster.occluded(p, q, fa, fb)
    assert not blocked.any(), f"{int(blocked.sum())} witnesses are blocked"
    return len(idx)


def random_node_points(scene, node: int, n: int, rng) -> np.ndarray:
    F = len(scene.faces)
    if node < F:
        tris = scene.faces.triangles[node]
        c = scene.corners[tris]
        area = 0.5 * np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)
        k = rng.choice(len(tris), size=n, p=area / area.sum())
        # barycentric margin 1e-3: the ray caster shortens segments by 1e-7 of the
        # scene size, so an end within that distance of a face's edge could slip past
        # the neighbouring face; such segments are artefacts, not visibility
        w = 1e-3 + (1 - 3e-3) * rng.dirichlet(np.ones(3), size=n)
        return np.einsum("nk,nkj->nj", w, c[k])
    w = node - F
    t = rng.uniform(1e-3, 1 - 1e-3, n)
    return scene.wedges.start[w] + t[:, None] * (scene.wedges.end[w] - scene.wedges.start[w])


def missed_visible_pairs(scene, graph, per_pair: int = 64, seed: int = 99,
                         caster=None) -> list[tuple]:
    """Dense random segment sampling: node pairs with a free sampled segment but no arc.

    For every ordered pair of distinct nodes, ``per_pair`` random segments are drawn;
    a segment counts when it leaves a face strictly from one side (and reaches the
    other face strictly from one side) and starts/ends in a wedge's free region.
    """
    rng = np.random.default_rng(seed)
    caster = caster or scene.raycaster
    F, N = graph.num_faces, graph.num_nodes
    pts = np.stack([random_node_points(scene, i, per_pair, rng) for i in range(N)])
    tol = 1e-9 * scene.scale
    A, B = np.triu_indices(N, 1)
    p = pts[A]
    q = pts[B][:, rng.permutation(per_pair)]

    def side_of(node, x):
        face = node < F
        f = np.where(face, node, 0)
        d = np.einsum("mkj,mj->mk", x, scene.faces.normal[f]) - scene.faces.offset[f][:, None]
        s = np.where(np.abs(d) > tol, np.sign(d), 0).astype(int)
        if len(scene.wedges):
            wi = np.where(face, 0, node - F)
            rel = x - scene.wedges.start[wi][:, None]
            free = ((np.einsum("mkj,mj->mk", rel, scene.wedges.n0[wi]) > tol)
                    | (np.einsum("mkj,mj->mk", rel, scene.wedges.nn[wi]) > tol))
            s = np.where(face[:, None], s, np.where(free, 2, 0))
        return s  # +-1 face side, 2 wedge free, 0 not admissible

    sa = side_of(A, q)   # side of A the segment leaves from
    sb = side_of(B, p)   # side of B it arrives on
    ok = (sa != 0) & (sb != 0)
    rows, cols = np.nonzero(ok)
    fa = np.where(A[rows] < F, A[rows], -1)
    fb = np.where(B[rows] < F, B[rows], -1)
    free = ~caster.occluded(p[rows, cols], q[rows, cols], fa, fb)
    missed = []
    seen = set()
    for r, c in zip(rows[free], cols[free]):
        a, b = int(A[r]), int(B[r])
        s1 = int(sa[r, c]) if a < F else 0
        s2 = int(sb[r, c]) if b < F else 0
        if (a, s1, b, s2) in seen:
            continue
        seen.add((a, s1, b, s2))
        if not graph.has_arc(a, b, s1, s2):
            missed.append((a, s1, b, s2, p[r, c], q[r, c]))
    return missed
