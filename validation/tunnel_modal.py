"""Tunnel engine vs modal theory: far-zone attenuation rates along the axis.

Cases (30 reflections, Hammersley launch in a 14-degree cone, 250 000 rays):

- rectangular 4 m x 3 m, eps_r 5, 0.01 S/m, 900 MHz, fit 500-1000 m (26 receivers),
  vs Emslie, Lagace and Strong 1975 (EH11, V and H), with 30 and with 50 reflections;
- rectangular 1.6 m x 1.2 m ITU concrete, 2.4 GHz, fit 200-400 m (26 receivers);
- circular, radius 2 m, no floor, eps_r 5, 0.01 S/m, 900 MHz and 2.4 GHz, fit
  400-1000 m (31 receivers), vs Marcatili and Schmeltzer 1964 (EH11);
- gentle bend: 2.4 GHz gallery with R = 600 m: extra attenuation over the straight
  gallery (H polarisation) vs first-order mode coupling
  (tests/test_tunnel_modal.py::bend_loss_factor);
- strong bend: 4 m x 3 m concrete at 2.4 GHz, R = 200 m, vs the whispering-gallery
  rate (tests/test_tunnel_modal.py::gallery_db_per_m), V and H.

Run: ``.venv/bin/python validation/tunnel_modal.py`` (about 12 minutes on 2 shared cores);
writes validation/out/tunnel_modal.md and tunnel_modal.png.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from raypath.physics.materials import SPEED_OF_LIGHT, ConstantMaterial, get_material  # noqa: E402
from raypath.simulator.tunnel.solver import TunnelSolver  # noqa: E402
from raypath.visibility.tunnel_geometry import (CircularProfile, CurvedSection,
                                                RectangularProfile, StraightSection, build_tunnel)
from references.tunnel_modes import bend_loss_factor, gallery_db_per_m  # noqa: E402
from references.tunnel_modes import emslie_db_per_m, fit_db_per_100m, marcatili_db_per_m

ROCK = ConstantMaterial(name="rock", relative_permittivity=5.0, conductivity_s_per_m=0.01)
CONCRETE = get_material("itu_concrete")
SOLVER = TunnelSolver(max_reflections=30, rays=250_000, cone_half_angle_deg=14)
# the 4 m x 3 m tunnel at 500-1000 m needs images beyond order 30 for its far-zone rate
SOLVER_50 = TunnelSolver(max_reflections=50, rays=250_000, cone_half_angle_deg=14)


def _rect(w, h, mat, x0, x1, n, length):
    tun = build_tunnel(RectangularProfile(w, h), [StraightSection(length)],
                       {"walls": mat, "floor": mat, "ceiling": mat})
    tx = np.array([1.0, 0.025 * w, 0.53 * h])
    x = np.linspace(x0, x1, n)
    rx = np.stack([x, np.full_like(x, -0.025 * w), np.full_like(x, 0.485 * h)], 1)
    return tun, tx, rx, x


def main() -> None:
    rows, curves = [], []
    cases = [("rect 4x3 m rock, 30 refl.", 9e8, _rect(4.0, 3.0, ROCK, 500, 1000, 26, 1100.0),
              "emslie"),
             ("rect 4x3 m rock, 50 refl.", 9e8, _rect(4.0, 3.0, ROCK, 500, 1000, 26, 1100.0),
              "emslie"),
             ("rect 1.6x1.2 m concrete", 2.4e9, _rect(1.6, 1.2, CONCRETE, 200, 400, 26, 500.0),
              "emslie")]
    circ = build_tunnel(CircularProfile(2.0), [StraightSection(1100.0)], {"walls": ROCK})
    zc = circ.profile.axis_height
    x = np.linspace(400, 1000, 31)
    rx = np.stack([x, np.full_like(x, -0.1), np.full_like(x, zc - 0.05)], 1)
    cases.append(("circular r=2 m rock", (9e8, 2.4e9), (circ, np.array([2.0, 0.15, zc + 0.1]),
                                                         rx, x), "marcatili"))
    for name, freqs, (tun, tx, rx, x), theory in cases:
        t0 = time.perf_counter()
        p = (SOLVER_50 if "50 refl" in name else SOLVER)(tun, tx, rx)
        wall = time.perf_counter() - t0
        for f in np.atleast_1d(freqs):
            for pol in ("V", "H"):
                g = 10 * np.log10(p.received_gain(f, pol))
                fit = fit_db_per_100m(x, g)
                eta = tun.materials["walls"].eta(f)
                if theory == "emslie":
                    prof = tun.profile
                    ref = 100 * emslie_db_per_m(f, prof.width, prof.height, eta, eta, pol)
                else:
                    ref = 100 * marcatili_db_per_m(f, tun.profile.radius, eta)
                rows.append((name, f, pol, fit, ref, wall, p.num_paths))
                curves.append((f"{name} {f / 1e9:g} GHz {pol}", x, g))
                print(rows[-1], flush=True)
    # bend
    f = 2.4e9
    lam = SPEED_OF_LIGHT / f
    w, h, R = 1.6, 1.2, 600.0
    mats = {"walls": CONCRETE, "floor": CONCRETE, "ceiling": CONCRETE}
    s = np.linspace(200.0, 400.0, 21)
    rates = {}
    for key, tun in (("straight", build_tunnel(RectangularProfile(w, h),
                                               [StraightSection(500.0)], mats)),
                     ("bent", build_tunnel(RectangularProfile(w, h),
                                           [StraightSection(10.0),
                                            CurvedSection(R, 490.0 / R, "left")], mats))):
        axis, tan = tun.axis_point(s)
        left = np.stack([-tan[:, 1], tan[:, 0], np.zeros_like(s)], 1)
        rx = axis - 0.04 * left + np.array([0.0, 0.0, -0.02])
        p = SOLVER(tun, np.array([1.0, 0.04, 0.64]), rx)
        g = 10 * np.log10(p.received_gain(f, "H"))
        rates[key] = fit_db_per_100m(s, g)
        curves.append((f"gallery 2.4 GHz H {key}", s, g))
    eta = CONCRETE.eta(f)
    side = 100 * 4.343 * lam**2 * (eta / np.sqrt(eta - 1)).real / w**3
    factor, two_c2 = bend_loss_factor(w, lam, R)
    bend = (rates["bent"] - rates["straight"], side * (factor - 1), two_c2, rates)
    strong = build_tunnel(RectangularProfile(4.0, 3.0),
                          [StraightSection(10.0), CurvedSection(200.0, 2.0, "left")], mats)
    s2 = np.linspace(150.0, 350.0, 11)
    axis, tan = strong.axis_point(s2)
    left = np.stack([-tan[:, 1], tan[:, 0], np.zeros_like(s2)], 1)
    rx = axis - 0.3 * left + np.array([0.0, 0.0, -0.1])
    p = TunnelSolver(max_reflections=30, rays=150_000, cone_half_angle_deg=25)(
        strong, np.array([2.0, 0.1, 1.6]), rx)
    for pol in ("V", "H"):
        g = 10 * np.log10(p.received_gain(f, pol))
        rows.append(("bend R=200 m, 4x3 m concrete", f, pol, fit_db_per_100m(s2, g),
                     100 * gallery_db_per_m(f, 200.0, 3.0, eta, eta, pol),
                     p.stats["t_total_s"], p.num_paths))
        curves.append((f"bend R=200 m 2.4 GHz {pol}", s2, g))
    out = ROOT / "validation" / "out"
    out.mkdir(parents=True, exist_ok=True)
    lines = ["| case | f [GHz] | pol | fitted [dB/100 m] | theory [dB/100 m] | rel. error | "
             "paths | solver time [s] |", "|---|---|---|---|---|---|---|---|"]
    for name, f, pol, fit, ref, wall, npaths in rows:
        lines.append(f"| {name} | {f / 1e9:g} | {pol} | {fit:.3f} | {ref:.3f} | "
                     f"{(fit - ref) / ref:+.1%} | {npaths} | {wall:.0f} |")
    lines.append(f"\nbend R = {R:g} m (2.4 GHz gallery, H): straight {bend[3]['straight']:.3f}, "
                 f"bent {bend[3]['bent']:.3f} dB/100 m; extra {bend[0]:.3f} vs mode coupling "
                 f"{bend[1]:.3f} dB/100 m (2 c2 = {bend[2]:.2f})")
    (out / "tunnel_modal.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5))
    for label, xx, g in curves:
        ax.plot(xx, g, lw=1, label=label)
    ax.set_xlabel("distance along the axis [m]")
    ax.set_ylabel("path gain [dB]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "tunnel_modal.png", dpi=110)


if __name__ == "__main__":
    main()
