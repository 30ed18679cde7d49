"""How far a deterministic result may be from the truth: the error fields of every radio result.

- **Order truncation**: the power of the paths of the highest order the solver allowed
  (``max_depth`` interactions) relative to the total, per receiver. In a lossy
  environment the power per order falls roughly geometrically, so the orders left
  out carry about this fraction again (times r / (1 - r) for a ratio r per order): a
  value of 1e-3 means the order limit costs about 0.004 dB. Zero where no path of the
  last order reaches (then the limit cost nothing that this estimate can see).
- **UTD validity**: UTD is an asymptotic (far-field) theory, valid for k s >> 1 with s
  the distances from the diffraction point to its neighbours on the path; the
  smallest k s over the diffracted paths is reported, and the paths under
  :data:`UTD_MIN_KS`.
- **Materials**: the ITU-R P.2040 materials outside their tabulated frequency ranges
  (extrapolated, :meth:`raypath.physics.materials.Material.validity_warnings`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from raypath.physics.materials import SPEED_OF_LIGHT
from raypath.simulator.interactions import InteractionType

FloatArray = npt.NDArray[np.float64]

UTD_MIN_KS = 10.0
"""k s below this (s: distance from a diffraction point to its neighbours) is flagged."""


def truncation_ratio(power: FloatArray, order: npt.NDArray[np.int64], owner: npt.NDArray[np.int64],
                     n_owners: int, last_order: int) -> FloatArray:
    """Per owner (receiver, cell), the power of contributions of ``order == last_order``
    over the total power ``power`` [1] (0 where there is none)."""
    total = np.bincount(owner, weights=power, minlength=n_owners)
    last = np.bincount(owner, weights=np.where(order == last_order, power, 0.0),
                       minlength=n_owners)
    return np.divide(last, total, out=np.zeros(n_owners), where=total > 0)


def summary(values: FloatArray) -> dict[str, float]:
    """max, median and 95th percentile of finite ``values`` (zeros when empty)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if not len(v):
        return {"max": 0.0, "median": 0.0, "p95": 0.0}
    return {"max": float(v.max()), "median": float(np.median(v)),
            "p95": float(np.percentile(v, 95))}


def utd_validity(paths, frequency_hz: float) -> dict[str, float | int | None]:
    """The smallest k s over the diffraction points of ``paths`` (a PathSet) and the
    diffracted paths with k s < :data:`UTD_MIN_KS`; ``min_ks`` None without diffraction."""
    types = np.asarray(paths.types)
    mask = np.asarray(paths.interaction_mask) & (types == int(InteractionType.DIFFRACTION))
    if not mask.any():
        return {"min_ks": None, "paths_below": 0, "threshold": UTD_MIN_KS}
    k = 2.0 * np.pi * frequency_hz / SPEED_OF_LIGHT
    v = np.asarray(paths.vertices)
    n = np.asarray(paths.num_interactions)
    tx = np.asarray(paths.transmitters)[0]
    rx = np.asarray(paths.receivers)[np.asarray(paths.rx)]
    p, i = np.nonzero(mask)
    prev = np.where((i > 0)[:, None], v[p, np.maximum(i - 1, 0)], tx)
    nxt = np.where((i + 1 < n[p])[:, None], v[p, np.minimum(i + 1, v.shape[1] - 1)], rx[p])
    s = np.minimum(np.linalg.norm(v[p, i] - prev, axis=1), np.linalg.norm(nxt - v[p, i], axis=1))
    ks = k * s
    below = np.unique(p[ks < UTD_MIN_KS])
    return {"min_ks": float(ks.min()), "paths_below": int(len(below)), "threshold": UTD_MIN_KS}


def material_validity(scene, frequencies_hz) -> list[str]:
    """Names of the scene's materials used outside their validity ranges."""
    f = np.atleast_1d(np.asarray(frequencies_hz, dtype=np.float64))
    return sorted({m.name for m in scene.materials if m.validity_warnings(f)})


def path_errors(scene, paths, max_depth: int) -> dict:
    """The error fields of a PathSet (see the module docstring)."""
    n_rx = len(paths.receivers)
    power = np.abs(np.asarray(paths.a)) ** 2
    trunc = truncation_ratio(power, np.asarray(paths.num_interactions), np.asarray(paths.rx),
                             n_rx, max_depth) if max_depth > 0 else np.zeros(n_rx)
    return {"truncation": {"per_receiver": trunc.tolist(), **summary(trunc),
                           "last_order": int(max_depth),
                           "meaning": "power of the last order over the total"},
            "utd": utd_validity(paths, paths.frequency_hz),
            "materials_outside_validity": material_validity(scene, paths.frequency_hz)}
