"""Tunnel launcher: launched rays vs fraction of exact paths found, axis-power error, time.

Straight rectangular tunnel (4 m x 3 m, concrete, 2.4 GHz, H and V), transmitter at
x = 2 m, 9 receivers on a line from 25 m to 400 m; up to 10 reflections. The
reference is the image method of references/tunnel_modes.py (exact, independent
code): for each number of launched rays, the fraction of the 221 image paths per
receiver that the launcher + refinement finds, the largest error of the received
power along the axis [dB], and the wall time (same machine, same run).

Run: ``.venv/bin/python validation/tunnel_rays.py`` (about 2 minutes on 2 cores);
writes validation/out/tunnel_rays.md and tunnel_rays.png.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from raypath.physics.materials import get_material  # noqa: E402
from raypath.simulator.tunnel.solver import TunnelSolver  # noqa: E402
from raypath.visibility.tunnel_geometry import RectangularProfile, StraightSection, build_tunnel  # noqa: E402
from references.tunnel_modes import image_coefficients, image_paths  # noqa: E402

F = 2.4e9
K = 10
W, H = 4.0, 3.0


def main() -> None:
    mat = get_material("itu_concrete")
    tun = build_tunnel(RectangularProfile(W, H), [StraightSection(500.0)],
                       {"walls": mat, "floor": mat, "ceiling": mat})
    tx = np.array([2.0, 0.3, 1.7])
    x = np.array([25, 50, 75, 100, 150, 200, 250, 300, 400], float)
    rx = np.stack([x, np.full_like(x, -0.4), np.full_like(x, 1.2)], 1)
    t0 = time.perf_counter()
    ref_gain = {}
    ref_len = []
    for pol in ("V", "H"):
        g = []
        for i in range(rx.shape[0]):
            paths = image_paths(tx, rx[i], W, H, K)
            if pol == "V":
                ref_len.append(np.sort([p["length"] for p in paths]))
            a = image_coefficients(paths, F, mat.eta(F), mat.eta(F), pol)
            tau = np.array([p["length"] for p in paths]) / 299_792_458.0
            g.append(abs(np.sum(a * np.exp(-2j * np.pi * F * tau))) ** 2)
        ref_gain[pol] = 10 * np.log10(np.array(g))
    t_ref = time.perf_counter() - t0
    rows = []
    for rays in (2_000, 8_000, 32_000, 128_000, 512_000):
        t1 = time.perf_counter()
        p = TunnelSolver(max_reflections=K, rays=rays, cone_half_angle_deg=70)(tun, tx, rx)
        wall = time.perf_counter() - t1
        found = []
        for i in range(rx.shape[0]):
            got = p.length_m[p.rx == i]
            hit = np.min(np.abs(ref_len[i][:, None] - got[None, :]), axis=1) < 1e-6 \
                if got.size else np.zeros(ref_len[i].size, bool)
            found.append(hit.mean())
        err = {pol: np.max(np.abs(10 * np.log10(p.received_gain(F, pol)) - ref_gain[pol]))
               for pol in ("V", "H")}
        rows.append((rays, np.array(found), err, wall, p.stats))
        print(f"rays {rays:>7}: found min {min(found):.3f} mean {np.mean(found):.3f}, "
              f"max |dP| V {err['V']:.3f} dB H {err['H']:.3f} dB, {wall:.1f} s", flush=True)
    out = ROOT / "validation" / "out"
    out.mkdir(parents=True, exist_ok=True)
    lines = ["| rays | found (min over rx) | found at 400 m | max axis-power error V [dB] | "
             "H [dB] | wall time [s] | launch [s] | refine [s] |",
             "|---|---|---|---|---|---|---|---|"]
    for rays, found, err, wall, st in rows:
        lines.append(f"| {rays} | {found.min():.3f} | {found[-1]:.3f} | {err['V']:.3f} | "
                     f"{err['H']:.3f} | {wall:.1f} | {st['t_launch_s']:.1f} | "
                     f"{st['t_refine_s']:.1f} |")
    lines.append(f"\nimage-method reference (Python loops, 9 x 221 paths, 2 polarisations): "
                 f"{t_ref:.1f} s")
    (out / "tunnel_rays.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for i, xi in enumerate(x):
        if xi in (50, 100, 200, 400):
            ax[0].semilogx([r[0] for r in rows], [r[1][i] for r in rows], "o-", label=f"{xi:g} m")
    ax[0].set_xlabel("launched rays")
    ax[0].set_ylabel("fraction of the 221 exact paths found")
    ax[0].legend(fontsize=8)
    ax[0].grid(True, alpha=0.3)
    ax[1].loglog([r[3] for r in rows], [max(r[2]["V"], 1e-6) for r in rows], "o-", label="V")
    ax[1].loglog([r[3] for r in rows], [max(r[2]["H"], 1e-6) for r in rows], "s-", label="H")
    ax[1].set_xlabel("wall time [s]")
    ax[1].set_ylabel("max axis-power error [dB]")
    ax[1].legend(fontsize=8)
    ax[1].grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "tunnel_rays.png", dpi=110)


if __name__ == "__main__":
    main()
