"""Analytic curved walls vs facetted meshes (flat and normal-interpolated facets).

Circular tunnel (radius 2 m, floor 0.5 m up, eps_r 5, 0.01 S/m) with a 30-degree
left bend of R = 150 m, 900 MHz, V polarisation, up to 8 reflections, 11 receivers
along the bend's axis. For each facetting (facets per circle, degrees per slice)
the received power along the axis is compared with the analytic tunnel: the mean
and largest |difference| [dB] of the interference pattern, path counts, and time.

Run: ``.venv/bin/python validation/tunnel_facets.py`` (about 3 minutes on 2 cores);
writes validation/out/tunnel_facets.md.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from raypath.physics.materials import ConstantMaterial  # noqa: E402
from raypath.simulator.tunnel.solver import TunnelSolver  # noqa: E402
from raypath.visibility.tunnel_geometry import (CircularProfile, CurvedSection, StraightSection,
                                                build_tunnel, facet_tunnel)

ROCK = ConstantMaterial(name="rock", relative_permittivity=5.0, conductivity_s_per_m=0.01)
F = 9e8


def main() -> None:
    tun = build_tunnel(CircularProfile(2.0, 0.5),
                       [StraightSection(10.0), CurvedSection(150.0, np.radians(30), "left")],
                       {"walls": ROCK, "floor": ROCK})
    s = np.linspace(30.0, 80.0, 11)
    axis, tan = tun.axis_point(s)
    rx = axis + np.array([0.0, 0.0, -0.2])
    (tx,), _ = tun.axis_point([3.0])
    tx = tx + np.array([0.0, 0.25, 0.1])
    solver = TunnelSolver(max_reflections=8, rays=60_000, cone_half_angle_deg=60)
    t0 = time.perf_counter()
    ref = solver(tun, tx, rx)
    t_ref = time.perf_counter() - t0
    g_ref = 10 * np.log10(ref.received_gain(F, "V"))
    lines = ["| walls | paths | mean abs(dP) [dB] | max abs(dP) [dB] | time [s] |",
             "|---|---|---|---|---|",
             f"| analytic (torus + plane) | {ref.num_paths} | 0 | 0 | {t_ref:.1f} |"]
    for facets, slice_deg in ((12, 5.0), (24, 2.0), (48, 1.0)):
        for interp in (False, True):
            fac = facet_tunnel(tun, facets=facets, max_angle_deg=slice_deg,
                               interpolate_normals=interp)
            t0 = time.perf_counter()
            p = solver(fac, tx, rx)
            wall = time.perf_counter() - t0
            g = 10 * np.log10(p.received_gain(F, "V"))
            d = np.abs(g - g_ref)
            lines.append(f"| {facets} facets, {slice_deg:g} deg slices, "
                         f"{'interpolated' if interp else 'flat'} normals | {p.num_paths} | "
                         f"{d.mean():.2f} | {d.max():.2f} | {wall:.1f} |")
            print(lines[-1], flush=True)
    out = ROOT / "validation" / "out"
    out.mkdir(parents=True, exist_ok=True)
    (out / "tunnel_facets.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
