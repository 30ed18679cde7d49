"""A-priori size of the candidate tree, from one sampled statistic of the scene.

The tree's growth per level is what makes a request cheap or hopeless, and it can
be estimated before a transmitter is known: from a sample of faces, count the faces
each one sees (rays from just in front of its centroid to sample points on every
other face, the better of its two sides), and take the mean, *b*. Sequences of
length k with r reflections, t transmissions and d diffractions are then counted as

    multinomial(k; r, t, d) * F * g^(k-1) * (W / F)^d,     g = min(GROWTH_PER_SEEN * b, F),

with F faces and W wedges. This is the service's guard against runaways before any
job starts (the solvers project the real tree's growth once its first levels are
built, :mod:`raypath.simulator.paths.candidates`). Measured against the beam-pruned
tree on the shipped scenes (validation/README.md, "A-priori tree size") it is
within 1.3x for rooms and street canyons and overestimates up to ~40x on a scene of
thin parallel layers (radar_wall), so it is only used to refuse requests far over
budget.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

GROWTH_PER_SEEN = 1.5
"""Tree growth per level over the mean number of faces a face sees (calibrated on
street_canyon, office and two_rooms; validation/README.md)."""
SAMPLE_FACES = 48
SAMPLES_PER_FACE = 4
MAX_RAYS = 4_000_000
"""Fewer sampled faces in large scenes, so that measuring takes seconds (munich: 20)."""


@dataclass(frozen=True)
class Branching:
    """What the estimate needs of a scene: faces, wedges, mean faces seen per face."""

    faces: int
    wedges: int
    seen_per_face: float

    def as_dict(self) -> dict:
        return asdict(self)


def measure_branching(scene, sample_faces: int = SAMPLE_FACES, seed: int = 0) -> Branching:
    """The scene's :class:`Branching` from ``sample_faces`` faces (fewer where that
    would cast over :data:`MAX_RAYS` occlusion rays: 2 sides x 4 points x F per face)."""
    faces = scene.faces
    n_faces = len(faces.normal)
    n_wedges = len(scene.wedges)
    if n_faces == 0:
        return Branching(0, n_wedges, 0.0)
    tri_face = np.asarray(faces.triangle_face)
    tri_centre = scene.corners.mean(axis=1)
    order = np.argsort(tri_face, kind="stable")
    first = np.searchsorted(tri_face[order], np.arange(n_faces))
    last = np.searchsorted(tri_face[order], np.arange(n_faces), side="right")
    centre = np.add.reduceat(tri_centre[order], first, axis=0) / (last - first)[:, None]
    pick = first[:, None] + ((last - first - 1)[:, None]
                             * np.linspace(0, 1, SAMPLES_PER_FACE)[None, :]).astype(np.int64)
    targets = 0.9 * tri_centre[order[pick]] + 0.1 * centre[:, None, :]   # (F, k, 3)
    ends = targets.reshape(-1, 3)
    end_faces = np.repeat(np.arange(n_faces), SAMPLES_PER_FACE)
    rng = np.random.default_rng(seed)
    affordable = max(8, MAX_RAYS // (2 * SAMPLES_PER_FACE * n_faces))
    sources = rng.choice(n_faces, size=min(sample_faces, affordable, n_faces), replace=False)
    offset = 1e-4 * scene.scale
    seen = []
    for s in sources:
        best = 0
        for side in (1.0, -1.0):
            origin = centre[s] + side * offset * faces.normal[s]
            starts = np.ascontiguousarray(np.broadcast_to(origin, ends.shape))
            blocked = scene.raycaster.occluded(starts, ends, np.full(len(ends), s), end_faces)
            visible = (~blocked).reshape(n_faces, SAMPLES_PER_FACE).any(axis=1)
            visible[s] = False
            best = max(best, int(visible.sum()))
        seen.append(best)
    return Branching(n_faces, n_wedges, float(np.mean(seen)))


def level_sizes(branching: Branching, max_reflections: int, max_transmissions: int,
                max_diffractions: int, max_depth: int | None) -> list[float]:
    """Estimated candidates of each length 1 .. depth (the solver's default depth:
    the sum of the orders)."""
    b = branching
    depth = max_reflections + max_transmissions + max_diffractions if max_depth is None \
        else max_depth
    if b.faces == 0 or depth <= 0:
        return []
    log_growth = math.log(max(min(GROWTH_PER_SEEN * b.seen_per_face, b.faces), 1.0))
    log_wedge = math.log(b.wedges / b.faces) if b.wedges else -math.inf
    sizes = []
    for k in range(1, depth + 1):
        log_terms = []
        for d in range(min(k, max_diffractions) + 1):
            if d and not b.wedges:
                continue
            for t in range(min(k - d, max_transmissions) + 1):
                r = k - d - t
                if r > max_reflections:
                    continue
                log_multinomial = (math.lgamma(k + 1) - math.lgamma(r + 1) - math.lgamma(t + 1)
                                   - math.lgamma(d + 1))
                log_terms.append(log_multinomial + math.log(b.faces) + (k - 1) * log_growth
                                 + (d * log_wedge if d else 0.0))
        if not log_terms:
            sizes.append(0.0)
            continue
        top = max(log_terms)
        log_total = top + math.log(sum(math.exp(x - top) for x in log_terms))
        sizes.append(math.exp(min(log_total, 690.0)))
    return sizes
