"""Wideband CFR of raypath against Sionna RT's ``Paths.cfr`` on the same scene and devices
(tests/test_cfr_sionna.py and validation/cfr_vs_sionna.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.sionna_bridge import (flatten, match, run_path_solver, set_devices,
                                             sionna_scene)
from raypath.simulator.wideband import channel as wideband

F_CENTRE = 3.5e9
BANDWIDTH = 100e6
DEPTH = 3


CASES = {
    "box": ([1.0, -1.0, 2.0], [[-2.0, 3.0, 1.5], [3.0, 3.0, 4.0]]),
    "simple_street_canyon": ([0.0, 0.0, 10.0], [[30.0, 5.0, 1.5], [-40.0, -3.0, 2.0],
                                               [20.0, 30.0, 1.5]]),
}
FLOOR_DB = -40.0


def sionna_cfr(rt, name, tx, rx, f_scene, freqs, refraction):
    """Sionna's CFR (n_rx, K) at ``freqs`` with its coefficients at ``f_scene``, and its paths."""
    import mitsuba as mi

    scene = sionna_scene(rt, name, f_scene)
    set_devices(rt, scene, tx, rx)
    paths = run_path_solver(rt, scene, DEPTH, refraction)
    # Sionna's frequencies are baseband (relative to scene.frequency): its cir carries
    # exp(-j 2 pi f_scene tau) already, so cfr(f - f_scene) is H at the passband f.
    base = np.asarray(freqs, np.float64) - f_scene
    h = paths.cfr(frequencies=mi.Float(base.astype(np.float32)), normalize_delays=False,
                  out_type="numpy")                           # complex64 numpy array
    h = np.asarray(h).astype(np.complex128)[:, 0, 0, 0, 0, :]       # [rx, K]
    return h, flatten(paths)


def subset(g, keep):
    """The paths ``keep`` of a PathGeometry."""
    return replace(g, rx=g.rx[keep], num_interactions=g.num_interactions[keep],
                   types=g.types[keep], primitives=g.primitives[keep], vertices=g.vertices[keep])


def ours(name, tx, rx, freqs, refraction, flat, keep=None):
    """raypath's channel at ``freqs`` (optionally only the paths ``keep``) and its PathSet."""
    scene = load_scene(f"sionna:{name}")
    solver = PathSolver(DEPTH, DEPTH if refraction else 0, max_depth=DEPTH)
    g = solver.trace(scene, tx, np.asarray(rx, float))
    if keep is not None:
        g = subset(g, np.asarray(keep, np.int64))
    ch = wideband.channel(scene, g, freqs, frequency_flat=flat, center_frequency_hz=F_CENTRE)
    return ch, solver(scene, tx, np.asarray(rx, float), F_CENTRE)


def db_error(h_ours, h_theirs):
    """Max |20 log10 |H_ours| - 20 log10 |H_theirs|| [dB] over the samples where both are above
    FLOOR_DB relative to that receiver's peak, and the fraction of samples compared."""
    worst, used, total = 0.0, 0, 0
    for a, b in zip(np.abs(h_ours), np.abs(h_theirs)):
        peak = max(a.max(), b.max())
        if peak == 0:
            continue
        both = (a > peak * 10 ** (FLOOR_DB / 20)) & (b > peak * 10 ** (FLOOR_DB / 20))
        total += a.size
        used += int(both.sum())
        if both.any():
            worst = max(worst, float(np.max(np.abs(20 * np.log10(a[both] / b[both])))))
    return worst, used / max(total, 1)


def compare(rt, name, points, refraction, per_frequency=5):
    """The three comparisons, with all of raypath's paths and with the paths both tools find."""
    tx, rx = CASES[name]
    freqs = np.linspace(F_CENTRE - BANDWIDTH / 2, F_CENTRE + BANDWIDTH / 2, points)
    h_s, sp = sionna_cfr(rt, name, tx, rx, F_CENTRE, freqs, refraction)
    _, ps = ours(name, tx, rx, freqs[:1], refraction, True)
    pairs, only_ours, only_sionna = match(ps, sp, 1e-3)
    out = {"scene": name, "refraction": refraction, "points": points,
           "paths_raypath": int(ps.num_paths), "paths_sionna": int(len(sp.rx)),
           "matched": len(pairs), "only_raypath": len(only_ours), "only_sionna": len(only_sionna)}
    fk = np.linspace(freqs[0], freqs[-1], per_frequency)
    h_sk = np.stack([sionna_cfr(rt, name, tx, rx, f, [f], refraction)[0][:, 0] for f in fk], 1)
    for label, keep in (("all", None), ("common", sorted(i for i, _ in pairs))):
        flat, _ = ours(name, tx, rx, freqs, refraction, True, keep)
        full, _ = ours(name, tx, rx, freqs, refraction, False, keep)
        out[f"{label}_flat_max_db"], out[f"{label}_fraction"] = db_error(flat.H, h_s)
        out[f"{label}_full_max_db"], _ = db_error(full.H, h_s)
        ours_k = ours(name, tx, rx, fk, refraction, False, keep)[0].H
        out[f"{label}_per_frequency_max_db"] = float(np.max(np.abs(
            20 * np.log10(np.abs(ours_k) / np.abs(h_sk)))))
        out[f"{label}_per_frequency_max_rel"] = float(np.max(
            np.abs(ours_k - h_sk) / np.abs(h_sk).max(axis=1, keepdims=True)))
        # the frequency-flat approximation itself (raypath only)
        out[f"{label}_flat_vs_full_max_db"], _ = db_error(flat.H, full.H)
    return out
