"""Checks of traced paths that do not use the image method."""

from __future__ import annotations

import numpy as np


def check_geometry_independently(scene, ps, i, tol=1e-6):
    """Law of reflection / straight transmission at every vertex, and a ray cast per segment.

    Independent of the image method: each segment is cast from its start and must
    first hit the next interaction's face at the segment's length (or nothing
    before the receiver).
    """
    n = ps.num_interactions[i]
    poly = np.concatenate([ps.transmitters, ps.vertices[i, :n], ps.receivers[ps.rx[i]][None]])
    k = np.diff(poly, axis=0)
    length = np.linalg.norm(k, axis=1)
    k = k / length[:, None]
    faces = scene.faces
    for j in range(n):
        f = ps.primitives[i, j]
        nrm = faces.normal[f]
        assert abs(nrm @ poly[j + 1] - faces.offset[f]) < tol * scene.scale
        if ps.types[i, j] == 1:
            expected = k[j] - 2 * (k[j] @ nrm) * nrm
        else:
            expected = k[j]
        np.testing.assert_allclose(k[j + 1], expected, atol=1e-7)
    rc = scene.raycaster
    eps = 1e-6 * scene.scale
    hits = rc.intersect(poly[:-1], k, eps, length + eps)
    for j in range(n):
        assert hits.hit[j] and hits.face[j] == ps.primitives[i, j]
        assert abs(hits.distance[j] - length[j]) < 1e-6 * scene.scale
    last = rc.intersect(poly[-2:-1], k[-1:], eps, length[-1:] - eps)
    assert not last.hit[0]
