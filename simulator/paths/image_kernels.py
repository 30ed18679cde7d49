"""Compiled back-tracking of image-method candidates (numba, optional).

:func:`backtrack` does for a batch of (candidate, receiver) pairs what the numpy code
of :func:`raypath.simulator.paths.image_method.solve_pairs` does before occlusion: the interaction points
from the receiver back towards the images, each inside its face (barycentric test on
the face's triangles, inclusive by ``eps``), the neighbouring path points on the
correct sides of each face, and no segment shorter than ``tol``. One pass per pair,
no temporaries, stopping at the first failed test. The arithmetic is that of the
numpy code, in scalar form and without fast-math (sums in the same order), so both
give the same paths; ``tests/test_coverage.py`` compares them. When numba is not
installed, or ``RAYPATH_NO_JIT`` is set, :data:`raypath.visibility.compiled.ENABLED` is
False and the numpy code runs.
"""

from __future__ import annotations

import numpy as np

from raypath.simulator.interactions import InteractionType
from raypath.visibility.compiled import jit

REFLECTION = int(InteractionType.REFLECTION)   # a plain int: numba compiles it as a constant


def _backtrack(cidx, ridx, rx, tx, faces, types, images, normal, offset, tri_a, tri_e1, tri_e2,
               num_tri, d00, d01, d11, den, tol, eps, ok, pts):
    """Fill ``ok`` (P,) and ``pts`` (P, j, 3) for the pairs ``cidx``/``ridx`` (see module)."""
    j = faces.shape[1]
    for q in range(cidx.shape[0]):
        c = cidx[q]
        r = ridx[q]
        px = rx[r, 0]
        py = rx[r, 1]
        pz = rx[r, 2]
        good = True
        for i in range(j - 1, -1, -1):
            f = faces[c, i]
            nx = normal[f, 0]
            ny = normal[f, 1]
            nz = normal[f, 2]
            dx = images[c, i + 1, 0] - px
            dy = images[c, i + 1, 1] - py
            dz = images[c, i + 1, 2] - pz
            dn = nx * dx + ny * dy + nz * dz
            if dn == 0.0:
                good = False
                break
            t = (offset[f] - (nx * px + ny * py + nz * pz)) / dn
            if not (t > 0.0 and t < 1.0):
                good = False
                break
            xx = px + t * dx
            xy = py + t * dy
            xz = pz + t * dz
            inside = False
            for s in range(num_tri[f]):
                wx = xx - tri_a[f, s, 0]
                wy = xy - tri_a[f, s, 1]
                wz = xz - tri_a[f, s, 2]
                d20 = wx * tri_e1[f, s, 0] + wy * tri_e1[f, s, 1] + wz * tri_e1[f, s, 2]
                d21 = wx * tri_e2[f, s, 0] + wy * tri_e2[f, s, 1] + wz * tri_e2[f, s, 2]
                dd = den[f, s]
                b1 = (d11[f, s] * d20 - d01[f, s] * d21) / dd
                b2 = (d00[f, s] * d21 - d01[f, s] * d20) / dd
                if b1 >= -eps and b2 >= -eps and 1.0 - b1 - b2 >= -eps:
                    inside = True
                    break
            if not inside:
                good = False
                break
            pts[q, i, 0] = xx
            pts[q, i, 1] = xy
            pts[q, i, 2] = xz
            px = xx
            py = xy
            pz = xz
        if good:
            for i in range(j):
                f = faces[c, i]
                nx = normal[f, 0]
                ny = normal[f, 1]
                nz = normal[f, 2]
                if i == 0:
                    ax, ay, az = tx[0], tx[1], tx[2]
                else:
                    ax, ay, az = pts[q, i - 1, 0], pts[q, i - 1, 1], pts[q, i - 1, 2]
                if i == j - 1:
                    bx, by, bz = rx[r, 0], rx[r, 1], rx[r, 2]
                else:
                    bx, by, bz = pts[q, i + 1, 0], pts[q, i + 1, 1], pts[q, i + 1, 2]
                sp = (ax * nx + ay * ny + az * nz) - offset[f]
                sn = (bx * nx + by * ny + bz * nz) - offset[f]
                if not (abs(sp) > tol and abs(sn) > tol):
                    good = False
                    break
                if types[c, i] == REFLECTION:
                    if not (sp * sn > 0):
                        good = False
                        break
                elif not (sp * sn < 0):
                    good = False
                    break
        if good:
            ax, ay, az = tx[0], tx[1], tx[2]
            for i in range(j + 1):
                if i == j:
                    bx, by, bz = rx[r, 0], rx[r, 1], rx[r, 2]
                else:
                    bx, by, bz = pts[q, i, 0], pts[q, i, 1], pts[q, i, 2]
                ex = bx - ax
                ey = by - ay
                ez = bz - az
                if not (np.sqrt(ex * ex + ey * ey + ez * ez) > tol):
                    good = False
                    break
                ax, ay, az = bx, by, bz
        ok[q] = good


_compiled = jit(_backtrack)


def backtrack(geometry, tx, rx, faces, types, images, cidx, ridx, tol: float, eps: float = 1e-9):
    """``ok`` (P,) bool and interaction points (P, j, 3) [m] of the pairs (compiled).

    ``geometry`` is a :class:`raypath.simulator.paths.candidates.FaceGeometry`; the other arguments
    are those of :func:`raypath.simulator.paths.image_method.solve_pairs`.
    """
    d00, d01, d11, den = geometry.gram
    n = len(cidx)
    ok = np.zeros(n, dtype=np.bool_)
    pts = np.zeros((n, faces.shape[1], 3))
    if n:
        _compiled(np.ascontiguousarray(cidx, np.int64), np.ascontiguousarray(ridx, np.int64),
                  np.ascontiguousarray(rx, np.float64), np.ascontiguousarray(tx, np.float64),
                  np.ascontiguousarray(faces, np.int64), np.ascontiguousarray(types, np.uint8),
                  np.ascontiguousarray(images, np.float64), geometry.normal, geometry.offset,
                  geometry.tri_a, geometry.tri_e1, geometry.tri_e2, geometry.num_triangles,
                  d00, d01, d11, den, float(tol), float(eps), ok, pts)
    return ok, pts
