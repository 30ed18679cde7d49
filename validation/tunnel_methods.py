"""Error against run time of each tunnel method and its accuracy knob.

- image method (straight 4 m x 3 m rock tunnel, 900 MHz, 200 receivers 20-1000 m): the
  order K against the K = 120 result (far-zone error, Emslie slope), timed;
- ray launching on the same tunnel and receivers: launched rays against the found
  fraction (exact by the image method), the completeness estimate and the time;
- hybrid ray-mode (circular r = 2 m, 900 MHz, 400-1000 m): number of modes, the
  transition distance and the launched rays against the error of the far-zone axis
  power and slope (Marcatili-Schmeltzer, the mode sum), and the continuity at the
  transition, timed.

Timings are wall times on this machine, in one process, every method against the
others in the same run. Writes validation/out/tunnel_methods.md.

    .venv/bin/python validation/tunnel_methods.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from raypath.simulator.tunnel.hybrid import HybridTunnelSolver  # noqa: E402
from raypath.simulator.tunnel.images import ImageTunnelSolver, paths_per_receiver  # noqa: E402
from raypath.simulator.tunnel.solver import TunnelSolver  # noqa: E402
from raypath.visibility.tunnel_geometry import (RectangularProfile, StraightSection,  # noqa: E402
                                                build_tunnel)
from references.tunnel_modes import (ROCK, circular_case, circular_mode_sum,  # noqa: E402
                                     emslie_db_per_m, fit_db_per_100m, marcatili_db_per_m)

OUT = Path(__file__).resolve().parent / "out" / "tunnel_methods.md"


class _Memo:
    """A ray solver that traces each (tunnel, tx, receivers) once (the mode sweeps reuse
    the same near-zone rays); ``seconds`` is the time of its first call."""

    def __init__(self, solver):
        self.solver, self.key, self.value, self.seconds = solver, None, None, 0.0

    def __call__(self, tunnel, tx, rx, frequency_hz=None, progress=None):
        key = (id(tunnel), np.asarray(tx).tobytes(), np.asarray(rx).tobytes())
        if key != self.key:
            t0 = time.perf_counter()
            self.key, self.value = key, self.solver(tunnel, tx, rx, frequency_hz=frequency_hz)
            self.seconds = time.perf_counter() - t0
        return self.value


def image_and_rays(quick: bool) -> list[str]:
    tun = build_tunnel(RectangularProfile(4.0, 3.0), [StraightSection(1100.0)],
                       {"walls": ROCK, "floor": ROCK, "ceiling": ROCK})
    tx = np.array([1.0, 0.1, 1.59])
    x = np.linspace(20.0, 1000.0, 100 if quick else 200)
    rx = np.stack([x, np.full_like(x, -0.1), np.full_like(x, 1.455)], axis=1)
    far = x >= 500.0
    eta = ROCK.eta(9e8)
    lines = ["## Image method: order against error and time (4 m x 3 m rock, 900 MHz, "
             f"{x.size} receivers 20-1000 m)", "",
             "| K | paths/rx | time [s] | max err 500-1000 m vs K=120 [dB] | slope V / H vs "
             "Emslie [%] |", "|---|---|---|---|---|"]
    ref = {}
    t0 = time.perf_counter()
    p = ImageTunnelSolver(120)(tun, tx, rx)
    ref = {pol: 10 * np.log10(p.received_gain(9e8, pol)) for pol in ("V", "H")}
    t_ref = time.perf_counter() - t0
    for k in (10, 20, 30, 40, 50, 60, 80):
        t0 = time.perf_counter()
        p = ImageTunnelSolver(k)(tun, tx, rx)
        g = {pol: 10 * np.log10(p.received_gain(9e8, pol)) for pol in ("V", "H")}
        dt = time.perf_counter() - t0
        err = max(np.max(np.abs(g[pol][far] - ref[pol][far])) for pol in ("V", "H"))
        slopes = [100 * (fit_db_per_100m(x[far], g[pol][far]) /
                         (100 * emslie_db_per_m(9e8, 4, 3, eta, eta, pol)) - 1) for pol in "VH"]
        lines.append(f"| {k} | {paths_per_receiver(k)} | {dt:.2f} | {err:.3f} | "
                     f"{slopes[0]:+.1f} / {slopes[1]:+.1f} |")
    lines += ["", f"K = 120 reference: {t_ref:.1f} s.", "",
              "## Ray launching on the same tunnel: rays against completeness and time", "",
              "| rays | K | time [s] | found (exact) | estimated completeness (min) | "
              "max err 500-1000 m vs image [dB] |", "|---|---|---|---|---|---|"]
    k = 30
    img = ImageTunnelSolver(k)(tun, tx, rx)
    g_img = 10 * np.log10(img.received_gain(9e8, "V"))
    for rays in ((10_000, 100_000) if quick else (10_000, 100_000, 1_000_000)):
        t0 = time.perf_counter()
        q = TunnelSolver(max_reflections=k, rays=rays)(tun, tx, rx)
        dt = time.perf_counter() - t0
        found = q.num_paths / img.num_paths
        g = 10 * np.log10(np.maximum(q.received_gain(9e8, "V"), 1e-300))
        err = np.max(np.abs(g[far] - g_img[far]))
        lines.append(f"| {rays:,} | {k} | {dt:.1f} | {found:.3f} | "
                     f"{q.stats['completeness']:.3f} | {err:.2f} |")
    t0 = time.perf_counter()
    ImageTunnelSolver(k)(tun, tx, rx).received_gain(9e8, "V")
    lines.append(f"\nThe image method at K = {k}: {time.perf_counter() - t0:.2f} s, complete.")
    return lines


def hybrid(quick: bool) -> list[str]:
    f = 9e8
    tun, tx, rx, x = circular_case(f)
    a, zc = tun.profile.radius, tun.profile.axis_height
    eta = ROCK.eta(f)
    ref_slope = 100 * marcatili_db_per_m(f, a, eta)
    ms = {pol: 20 * np.log10(np.abs(circular_mode_sum(f, a, eta, tx - [0, 0, zc], rx - [0, 0, zc],
                                                        vec, vec)))
          for pol, vec in (("V", [0.0, 1.0]), ("H", [1.0, 0.0]))}
    lines = ["## Hybrid ray-mode (circular r = 2 m, 900 MHz, 400-1000 m)", "",
             "| rays | transition [m] | modes | time near-zone rays / aperture + modes [s] | max err vs mode sum "
             "V / H [dB] | slope vs M-S V / H [%] | continuity V / H [dB] |",
             "|---|---|---|---|---|---|---|"]
    cases = [(40_000, None, j) for j in ((10, 30, 60) if quick else (10, 20, 30, 60, 120))]
    cases += [(40_000, s, 60) for s in ((25.0, 100.0) if quick else (25.0, 75.0, 100.0))]
    cases += [(r, None, 60) for r in ((10_000,) if quick else (10_000, 150_000))]
    memos: dict = {}
    for rays, s_t, j in cases:
        memo = memos.setdefault((rays, s_t), _Memo(TunnelSolver(max_reflections=30, rays=rays,
                                                                cone_half_angle_deg=14)))
        t0 = time.perf_counter()
        res = HybridTunnelSolver(memo, transition_m=s_t, n_modes=j)(tun, tx, rx, f)
        total = time.perf_counter() - t0
        errs, slopes = [], []
        for pol in ("V", "H"):
            g = 10 * np.log10(res.received_gain(f, pol))
            errs.append(np.max(np.abs(g - ms[pol])))
            slopes.append(100 * (fit_db_per_100m(x, g) / ref_slope - 1))
        c = res.continuity
        lines.append(f"| {rays:,} | {res.transition_m:.0f} | {j} | {memo.seconds:.1f} / "
                     f"{max(total - memo.seconds, 0.0):.1f} | {errs[0]:.2f} / {errs[1]:.2f} | "
                     f"{slopes[0]:+.1f} / {slopes[1]:+.1f} | "
                     f"{c['window_difference_db_V']:+.2f} / {c['window_difference_db_H']:+.2f} |")
    lines += ["", "Modes time includes the mode solver (1-2 s for 60 modes) and the "
              "projection; with a cached ray run, the rays column is the near-zone and "
              "cross-section tracing of that run's first use."]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer points and settings")
    args = ap.parse_args()
    lines = ["# Tunnel methods: error against run time", ""]
    lines += image_and_rays(args.quick) + [""] + hybrid(args.quick)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
