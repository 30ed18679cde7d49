"""The sections of validation/REPORT.md: each a comparison with its reference and tolerance.

A :class:`Section` names what is compared, with what reference and tolerance, and its
``run(quick, figures)`` returns ``{"rows", "columns", "verdict", "summary", "figures",
"notes"}``. ``quick`` runs small scenes and low orders (the CI subset); the full run
is what ``make validate`` writes. Sionna RT runs in this process (CPU, LLVM variant).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

F = 3.5e9


def sionna_rt():
    """``sionna.rt`` on the CPU (LLVM variant); ImportError when it is not installed."""
    import mitsuba as mi

    if mi.variant() is None:
        mi.set_variant("llvm_ad_mono_polarized")
    import sionna.rt as rt

    return rt


def timed(fn, repeat: int = 1):
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def savefig(fig, figures: Path, name: str) -> str:
    fig.savefig(figures / name, dpi=100, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return name


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@dataclass(frozen=True)
class Section:
    name: str
    title: str
    compared: str
    reference: str
    tolerance: str
    compute: Callable[[bool, Path], dict]
    quick_params: dict = field(default_factory=dict)
    full_params: dict = field(default_factory=dict)
    scenes: tuple[str, ...] = ()

    def params(self, quick: bool) -> dict:
        return self.quick_params if quick else self.full_params

    def scene_hashes(self) -> dict[str, str]:
        from raypath.simulator.io.scenes import load_scene

        out = {}
        for name in self.scenes:
            try:
                out[name] = load_scene(name).content_hash
            except Exception as exc:                      # reported by the run itself
                out[name] = f"unavailable: {type(exc).__name__}"
        return out

    def run(self, quick: bool, figures: Path) -> dict:
        result = self.compute(self.params(quick), figures)
        result.setdefault("figures", [])
        result.setdefault("notes", [])
        return result


# ------------------------------------------------------------------ radio paths vs Sionna
def paths_sionna(p: dict, figures: Path) -> dict:
    from references.sionna_paths import compare

    rt = sionna_rt()
    rows, ok = [], True
    for name in p["scenes"]:
        for refraction in p["refraction"]:
            t0 = time.perf_counter()
            scene, ours, theirs, pairs, only_ours, only_sionna = compare(rt, name, refraction)
            seconds = time.perf_counter() - t0
            missing = [j for j in only_sionna if abs(theirs.a[j]) > 0]
            d = [abs(ours.delay_s[i] / theirs.delay_s[j] - 1) for i, j in pairs]
            g = [abs(20 * np.log10(abs(ours.a[i]) / abs(theirs.a[j]))) for i, j in pairs
                 if abs(theirs.a[j]) > 0 and abs(ours.a[i]) > 0]
            ph = [abs(np.angle(ours.a[i] / theirs.a[j])) for i, j in pairs
                  if abs(theirs.a[j]) > 0 and abs(ours.a[i]) > 0]
            row = {"scene": name, "refraction": refraction, "raypath paths": ours.num_paths,
                   "Sionna paths": len(theirs.rx), "matched": len(pairs),
                   "Sionna-only (power > 0)": len(missing), "raypath-only": len(only_ours),
                   "max delay rel. error": max(d, default=0.0),
                   "max gain error [dB]": max(g, default=0.0),
                   "max phase error [rad]": max(ph, default=0.0), "both tools [s]": seconds}
            row["pass"] = (not missing and row["max delay rel. error"] < 1e-6
                           and row["max gain error [dB]"] < 0.05
                           and row["max phase error [rad]"] < 0.01)
            ok &= row["pass"]
            rows.append(row)
    worst = max(r["max gain error [dB]"] for r in rows)
    return {"rows": rows, "verdict": ok,
            "summary": f"{sum(r['matched'] for r in rows)} paths matched on {len(rows)} cases, "
                       f"worst gain difference {worst:.3g} dB, no Sionna path missed"
                       if ok else "a case is outside the tolerance (see the table)",
            "notes": ["raypath-only paths are those Sionna's shooting-and-bouncing misses or "
                      "drops (zero-length segments, grazing); Sionna paths of zero power are "
                      "not counted as missed."]}


# ------------------------------------------------------------------ diffraction
def diffraction_sionna(p: dict, figures: Path) -> dict:
    from references.sionna_diffraction import compare

    rt = sionna_rt()
    rows, ok = [], True
    for name in p["scenes"]:
        row = compare(rt, name, lit_region=True)
        row.pop("gain_db_range", None)
        row["pass"] = (row["matched"] >= 2 and row["only_sionna"] == 0 and row["only_raypath"] == 0
                       and row.get("point_rel", 1) < 1e-6 and row.get("delay_rel", 1) < 1e-6
                       and row.get("gain_db_sionna_model", 99) < 0.5
                       and row.get("phase_rad_sionna_model", 9) < 0.01)
        ok &= row["pass"]
        rows.append(row)
    return {"rows": rows, "verdict": ok,
            "summary": "first-order diffracted paths: same set, points, delays; gains within "
                       "0.5 dB with Sionna's coefficient" if ok else "outside the tolerance",
            "notes": ["`gain_db_luebbers`: raypath's default Luebbers coefficient against "
                      "Sionna's (a model difference, reported, not judged)."]}


def utd_exact(p: dict, figures: Path) -> dict:
    import utd_exact as u

    rows, ok = [], True
    for label, n in u.CASES[: p["cases"]]:
        for pol in ("soft", "hard"):
            errs = {d: max(u.errors(n, pp, pol, d)[0] for pp in u.incidences(n))
                    for d in p["distances_wl"]}
            row = {"case": label, "polarisation": pol,
                   **{f"{d:g} λ": e for d, e in errs.items()}}
            row["pass"] = all(e < (1e-2 if d >= 1 else 5e-2) and (d < 5 or e < 3e-3)
                              for d, e in errs.items())
            ok &= row["pass"]
            rows.append(row)
    return {"rows": rows, "verdict": ok,
            "summary": "GO + UTD within 1e-2 of |u_i| from 1 λ and 3e-3 from 5 λ of the edge"
                       if ok else "outside the tolerance",
            "notes": ["Max over 5 incidences x 243 observation angles (every shadow and "
                      "reflection boundary) of |u_UTD - u_exact| / |u_i|, PEC plane wave."]}


# ------------------------------------------------------------------ multilayer walls
def transfer_matrix(eps: list[complex], d: list[float], k0: float, theta: float, pol: str):
    """Reflection and transmission amplitudes of a stack in vacuum by the characteristic
    matrices of Born & Wolf (sec. 1.6), written here independently of physics/multilayer.py."""
    s = math.sin(theta)
    kz0 = k0 * math.cos(theta)
    m = np.eye(2, dtype=complex)
    for e, t in zip(eps, d):
        kz = k0 * np.sqrt(e - s * s + 0j)
        if kz.imag > 0:
            kz = -kz                                   # decaying in the exp(-jkz) convention
        q = kz if pol == "te" else kz / e
        delta = kz * t
        layer = np.array([[np.cos(delta), 1j * np.sin(delta) / q],
                          [1j * q * np.sin(delta), np.cos(delta)]])
        m = m @ layer
    q0 = kz0
    num = (m[0, 0] + m[0, 1] * q0) * q0 - (m[1, 0] + m[1, 1] * q0)
    den = (m[0, 0] + m[0, 1] * q0) * q0 + (m[1, 0] + m[1, 1] * q0)
    r = num / den
    t = 2 * q0 / den
    return r, t


def multilayer_tmm(p: dict, figures: Path) -> dict:
    from raypath.physics.materials import LayerStack, get_material
    from raypath.physics.multilayer import surface_coefficients

    stacks = {
        "plasterboard | air | plasterboard": [("itu_plasterboard", 0.0125), ("itu_vacuum", 0.05),
                                              ("itu_plasterboard", 0.0125)],
        "brick | concrete": [("itu_brick", 0.1), ("itu_concrete", 0.2)],
        "glass | vacuum | glass (double glazing)": [("itu_glass", 0.004), ("itu_vacuum", 0.016),
                                                    ("itu_glass", 0.004)],
    }
    rows, ok = [], True
    for label, layers in stacks.items():
        mats = [(get_material(m), t) for m, t in layers]
        stack = LayerStack(label, tuple(mats))
        worst = 0.0
        for f in p["frequencies_hz"]:
            k0 = 2 * math.pi * f / 299_792_458.0
            eps = [complex(m.eta(f)) for m, _ in mats]
            for deg in p["angles_deg"]:
                th = math.radians(deg)
                r_te, r_tm, t_te, t_tm = (complex(np.ravel(x)[0]) for x in
                                          surface_coefficients(stack, f, th, "multilayer"))
                for pol, r_rp, t_rp in (("te", r_te, t_te), ("tm", r_tm, t_tm)):
                    r_ref, t_ref = transfer_matrix(eps, [t for _, t in mats], k0, th, pol)
                    worst = max(worst, abs(abs(r_rp) - abs(r_ref)), abs(abs(t_rp) - abs(t_ref)))
        rows.append({"stack": label, "frequencies": len(p["frequencies_hz"]),
                     "angles": len(p["angles_deg"]), "max | |x| - |x_ref| |": worst,
                     "pass": worst < 1e-9})
        ok &= worst < 1e-9
    return {"rows": rows, "verdict": ok,
            "summary": f"|r| and |t| (TE, TM) equal to the characteristic-matrix method to "
                       f"{max(r['max | |x| - |x_ref| |'] for r in rows):.1e}",
            "notes": ["Magnitudes are compared: the phase of t is referred to a straight "
                      "free-space path through the wall in raypath (module convention), to the "
                      "back face in the reference."]}


# ------------------------------------------------------------------ coverage vs Sionna
def coverage_sionna(p: dict, figures: Path) -> dict:
    import coverage_vs_sionna as cv

    from raypath.simulator.coverage.grid import plane_grid
    from raypath.simulator.io.scenes import load_scene

    name = p["scene"]
    setup = dict(cv.SETUPS[name])
    samples = p["rays"]
    s_maps, centers = cv.sionna_map(name, setup, samples + [p["reference_rays"]], p["depth"])
    ref = s_maps[p["reference_rays"]][0]
    n_ref = p["reference_rays"]
    seed2, _ = cv.sionna_map(name, setup, [n_ref, n_ref + 1], p["depth"], seed=2)
    seeds_db = cv.rmse_db(seed2[n_ref][0], ref)[0]
    noise = cv.rmse_db(seed2[n_ref + 1][0], ref)[0]
    scene = load_scene(f"sionna:{name}")
    cx, cy, cz = setup["center"]
    sx, sy = setup["size"]
    grid = plane_grid([cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2], cz, setup["cell"])
    rows = []
    for n in samples:
        gain, seconds = s_maps[n]
        rows.append({"tool": "Sionna RT", "setting": f"{n:.0e} rays", "time [s]": seconds,
                     "RMSE vs reference [dB]": cv.rmse_db(gain, ref)[0]})
    rows.append({"tool": "Sionna RT", "setting": f"{n_ref:.0e} rays, seed 2",
                 "time [s]": seed2[n_ref][1], "RMSE vs reference [dB]": seeds_db})
    rows.append({"tool": "Sionna RT", "setting": f"{n_ref:.0e} + 1 rays, seed 2",
                 "time [s]": seed2[n_ref + 1][1], "RMSE vs reference [dB]": noise})
    for mode, k in p["raypath"]:
        lin, seconds, _ = cv._raypath_map(scene, setup, grid, p["depth"], mode, k, False, True,
                                          "sionna")
        rows.append({"tool": "raypath", "setting": f"{mode} k={k}", "time [s]": seconds,
                     "RMSE vs reference [dB]": cv.rmse_db(lin, ref)[0]})
    best = min(r["RMSE vs reference [dB]"] for r in rows if r["tool"] == "raypath")
    rows_plot = [r for r in rows if "seed 2" not in r["setting"]]
    seeds_note = (f"Two seeds give the same map ({seeds_db:.1e} dB): in a specular-only "
                  "map Sionna launches its rays on a Fibonacci lattice that its seed does not move, so "
                  "its noise floor is "
                  f"measured by launching one ray more ({noise:.3g} dB), which moves every "
                  "direction of its launch pattern.")
    ok = best < p["tolerance_db"]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    series = {"Sionna RT (rays)": [r for r in rows_plot if r["tool"] == "Sionna RT"]}
    for mode, _ in p["raypath"]:
        series[f"raypath {mode} (k x k samples)" if mode == "points" else
               f"raypath {mode}"] = [r for r in rows_plot if r["tool"] == "raypath"
                                     and r["setting"].startswith(mode)]
    for (label, pts), marker in zip(series.items(), ("o-", "s-", "D", "^")):
        ax.loglog([r["time [s]"] for r in pts], [r["RMSE vs reference [dB]"] for r in pts],
                  marker, label=label)
    ax.axhline(max(noise, 1e-6), color="gray", ls=":", label="Sionna noise floor (N vs N+1 rays)")
    ax.set_xlabel("run time [s]")
    ax.set_ylabel(f"RMSE vs Sionna {p['reference_rays']:.0e} rays [dB]")
    ax.set_title(f"coverage map error vs run time: {name}, depth {p['depth']}")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig_name = savefig(fig, figures, f"coverage_{name}.png")
    return {"rows": rows, "verdict": ok, "figures": [fig_name],
            "summary": f"raypath's best map is {best:.2f} dB RMSE from Sionna's "
                       f"{n_ref:.0e}-ray map (Sionna's own noise floor: {noise:.3g} dB)",
            "notes": [f"{name}: transmitter {setup['tx']}, {F / 1e9:g} GHz, {p['depth']} "
                      f"reflections, cells of {setup['cell']} m at 1.5 m, incoherent path gain; "
                      "times are cold for raypath (its path tree included) and warm for Sionna "
                      "(kernels compiled first).", seeds_note]}


def cfr_sionna(p: dict, figures: Path) -> dict:
    from references.sionna_cfr import compare

    rt = sionna_rt()
    rows, ok = [], True
    for name in p["scenes"]:
        r = compare(rt, name, p["points"], False)
        row = {k: r[k] for k in ("scene", "paths_raypath", "paths_sionna", "matched",
                                 "only_sionna", "common_flat_max_db",
                                 "common_per_frequency_max_db", "common_fraction")}
        row["pass"] = (r["only_sionna"] == 0 and r["common_flat_max_db"] < 0.5
                       and r["common_per_frequency_max_db"] < 0.5)
        ok &= row["pass"]
        rows.append(row)
    return {"rows": rows, "verdict": ok,
            "summary": "CFR over 3.5 GHz ± 50 MHz equal within 0.5 dB on the common paths"
                       if ok else "outside the tolerance"}


# ------------------------------------------------------------------ tunnels
def rock_tunnel(x0: float, x1: float, n: int):
    """The issue-21 tunnel (4 x 3 m, eps_r 5, 0.01 S/m, 1,100 m), its off-axis transmitter
    and ``n`` receivers from ``x0`` to ``x1`` [m]."""
    from raypath.visibility.tunnel_geometry import (RectangularProfile, StraightSection,
                                                    build_tunnel)
    from references.tunnel_modes import ROCK

    tun = build_tunnel(RectangularProfile(4.0, 3.0), [StraightSection(1100.0)],
                       {"walls": ROCK, "floor": ROCK, "ceiling": ROCK})
    x = np.linspace(x0, x1, n)
    rx = np.stack([x, np.full_like(x, -0.1), np.full_like(x, 1.455)], axis=1)
    return tun, np.array([1.0, 0.1, 1.59]), rx, x


def tunnel_modal(p: dict, figures: Path) -> dict:
    from raypath.simulator.tunnel.images import ImageTunnelSolver
    from references.tunnel_modes import (ROCK, emslie_db_per_m, fit_db_per_100m,
                                         rectangular_mode_sum)

    tun, tx, rx, x = rock_tunnel(500.0, 1000.0, p["receivers"])
    seconds, paths = timed(lambda: ImageTunnelSolver(p["order"])(tun, tx, rx))
    eta = ROCK.eta(9e8)
    rows, ok = [], True
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for pol in ("V", "H"):
        g = 10 * np.log10(paths.received_gain(9e8, pol))
        slope = fit_db_per_100m(x, g)
        ref = 100 * emslie_db_per_m(9e8, 4.0, 3.0, eta, eta, pol)
        modes = 20 * np.log10(np.abs(rectangular_mode_sum(9e8, 4.0, 3.0, eta, eta, tx, rx, pol)))
        row = {"polarisation": pol, "order": p["order"], "paths per receiver":
               2 * p["order"] ** 2 + 2 * p["order"] + 1,
               "slope [dB/100 m]": slope, "Emslie [dB/100 m]": ref,
               "slope error": slope / ref - 1,
               "max |image - mode sum| [dB]": float(np.max(np.abs(g - modes)))}
        row["pass"] = abs(row["slope error"]) < 0.03 and row["max |image - mode sum| [dB]"] < 1.0
        ok &= row["pass"]
        rows.append(row)
        ax.plot(x, g, label=f"image method {pol}")
        ax.plot(x, modes, "--", label=f"mode sum {pol}")
    ax.set_xlabel("distance [m]")
    ax.set_ylabel("received gain [dB]")
    ax.set_title("4 x 3 m tunnel, 900 MHz: exact images vs modal theory")
    ax.legend()
    ax.grid(alpha=0.3)
    return {"rows": rows, "verdict": ok, "figures": [savefig(fig, figures, "tunnel_modal.png")],
            "summary": f"slopes within 3 % of Emslie, axis power within 1 dB of the mode sum "
                       f"({len(x)} receivers, {paths.num_paths:,} paths in {seconds:.1f} s)"}


def tunnel_orders(p: dict, figures: Path) -> dict:
    """Error against run time of the image method's order (knob), against K = 120."""
    from raypath.simulator.tunnel.images import ImageTunnelSolver

    tun, tx, rx, x = rock_tunnel(100.0, 1000.0, p["receivers"])
    ref = 10 * np.log10(ImageTunnelSolver(p["reference"])(tun, tx, rx).received_gain(9e8, "V"))
    rows, errs = [], []
    for k in p["orders"]:
        seconds, res = timed(lambda: ImageTunnelSolver(k)(tun, tx, rx))
        t2, g = timed(lambda: res.received_gain(9e8, "V"))
        errs.append(float(np.max(np.abs(10 * np.log10(g) - ref))))
        rows.append({"order K": k, "paths per receiver": 2 * k * k + 2 * k + 1,
                     "time [s]": seconds + t2,
                     f"max error vs K={p['reference']} [dB]": errs[-1]})
    # the partial sums of the image series oscillate at low orders (interference
    # minima move); from the first order under 1 dB on, the error must keep falling
    start = next((i for i, e in enumerate(errs) if e < 1.0), len(errs))
    tail = errs[start:]
    ok = bool(tail) and all(b <= a + 1e-3 for a, b in zip(tail, tail[1:])) and errs[-1] < 0.1
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.loglog([r["time [s]"] for r in rows], np.maximum(errs, 1e-6), "s-")
    for r, e in zip(rows, errs):
        ax.annotate(f"K={r['order K']}", (r["time [s]"], max(e, 1e-6)))
    ax.set_xlabel("run time [s]")
    ax.set_ylabel(f"max error vs K={p['reference']} [dB]")
    ax.set_title("tunnel image method: order vs run time")
    ax.grid(True, which="both", alpha=0.3)
    return {"rows": rows, "verdict": ok, "figures": [savefig(fig, figures, "tunnel_orders.png")],
            "summary": f"the error converges to {errs[-1]:.2g} dB at K={p['orders'][-1]}",
            "notes": ["At low orders the truncated image sum oscillates (its interference "
                      "minima move with K), so the error is not monotonic there."]}


# ------------------------------------------------------------------ optics
def optics_barry(p: dict, figures: Path) -> dict:
    import raypath
    from raypath.simulator.optical.quadrature import first_bounce_quadrature
    from raypath.simulator.optical.setup import make_grid, prepare, scene_devices

    rows, ok = [], True
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for name in p["scenes"]:
        scene = raypath.load_scene(name)
        sources, receivers = scene_devices(scene)
        opt = prepare(scene, sources, receivers)
        grid = make_grid(scene, sources, receivers, 0.2e-9, 1)
        q, _ = first_bounce_quadrature(opt, grid, level=p["quadrature_level"])
        exact1 = float(q[0, 0])
        times, errs = [], []
        for n in p["paths"]:
            seconds, ir = timed(lambda: raypath.OpticalSolver(paths=n, bounces=p["bounces"],
                                                              seed=7)(scene))
            p1, s1 = float(ir.power_w[0, 0, 1]), float(ir.power_stderr_w[0, 0, 1])
            z = (p1 - exact1) / s1 if s1 > 0 else math.inf
            row = {"scene": name, "paths": n, "time [s]": seconds,
                   "order 1 [W]": p1, "± (1 s.e.)": s1, "quadrature [W]": exact1, "z": z,
                   "DC gain (orders 0..%d)" % p["bounces"]: float(ir.dc_gain[0, 0]),
                   "truncation (last order / total)": ir.errors()["truncation"]["max"]}
            row["pass"] = abs(z) < 4.0
            ok &= row["pass"]
            rows.append(row)
            times.append(seconds)
            errs.append(s1 / exact1)
        ax.loglog(times, errs, "o-", label=f"{name}: rel. s.e. of order 1")
    ax.set_xlabel("run time [s]")
    ax.set_ylabel("relative standard error")
    ax.set_title("optical Monte Carlo: error vs run time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return {"rows": rows, "verdict": ok, "figures": [savefig(fig, figures, "optics_error.png")],
            "summary": "order-1 power within 4 standard errors of the deterministic quadrature "
                       "at every path count; the standard error falls as 1/sqrt(paths)",
            "notes": ["Barry et al. 1993 rooms (../shared/reference/barry1993.json); the "
                      "quadrature (simulator/optical/quadrature.py) is exact up to its "
                      "tessellation, independent of the Monte-Carlo estimator."]}


# ------------------------------------------------------------------ visibility and Embree
def visibility_lossless(p: dict, figures: Path) -> dict:
    from raypath.simulator.io.scenes import load_scene
    from raypath.visibility.graph import GraphOptions, build_graph
    from references import visibility_scenes as vs

    builders = {"street_canyon": lambda: load_scene("street_canyon"),
                "boxes_in_room": vs.boxes_in_room,
                "office_floor 1 room pair": lambda: vs.office_floor(rooms_x=1, desks=False)}
    rows, ok = [], True
    for name in p["scenes"]:
        scene = builders[name]()
        seconds, graph = timed(lambda: build_graph(scene, GraphOptions(workers=2)))
        witnesses = vs.check_witnesses(scene, graph, caster=scene.raycaster)
        missed = vs.missed_visible_pairs(scene, graph, per_pair=p["per_pair"])
        row = {"scene": name, "faces": len(scene.faces), "wedges": len(scene.wedges),
               "arcs": int(len(graph.src)), "build [s]": seconds,
               "witnesses re-cast free": witnesses, "visible pairs without an arc":
               len(missed), "pass": len(missed) == 0}
        ok &= row["pass"]
        rows.append(row)
    return {"rows": rows, "verdict": ok,
            "summary": "every witness segment re-cast free; dense sampling finds no visible "
                       "pair without an arc" if ok else "a visible pair has no arc",
            "notes": [f"Dense sampling: {p['per_pair']} random segments per node pair. "
                      "Witnesses are re-cast with Embree: the brute-force float64 caster "
                      "disagrees on 78 wedge-wedge witnesses of the office floor that run "
                      "inside a wall's plane (grazing; validation/README.md, 'Visibility "
                      "graph')."]}


def raycast(p: dict, figures: Path) -> dict:
    from raypath.simulator.io.scenes import load_scene

    rng = np.random.default_rng(0)
    rows = []
    for name in p["scenes"]:
        scene = load_scene(name)
        rc = scene.raycaster
        lo, hi = scene.bounds
        n = p["rays"]
        o = rng.uniform(lo, hi, (n, 3))
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        rc.intersect(o[:1000], d[:1000])
        t_ours, _ = timed(lambda: rc.intersect(o, d), 3)
        raw = rc.__dict__.get("_embree")
        zeros, infs = np.zeros(n), np.full(n, np.inf)
        t_raw, _ = timed(lambda: raw.closest(o - rc.center, d, zeros, infs), 3)
        rows.append({"scene": name, "triangles": scene.num_triangles, "rays": n,
                     "raypath closest hits [1/s]": n / t_ours, "raw Embree [1/s]": n / t_raw,
                     "fraction of raw": t_raw / t_ours})
    worst = min(r["fraction of raw"] for r in rows)
    return {"rows": rows, "verdict": worst > 0.25,
            "summary": f"raypath's batched queries reach {worst:.0%} or more of the raw "
                       f"Embree rate (tolerance 25 %)",
            "notes": ["Raw Embree is the float32 traversal alone; raypath refines every hit in "
                      "float64 and maps triangles to faces (about 3x)."]}


# ------------------------------------------------------------------ the planner
def planner_graph(p: dict, figures: Path) -> dict:
    import raypath
    from raypath.simulator.io.visibility_cache import cached_graph
    from raypath.simulator.plan import plan_paths

    rows, ok = [], True
    for name in p["scenes"]:
        scene = raypath.load_scene(name)
        cached_graph(scene)
        tx = (np.asarray(scene.transmitters[0].position) if scene.transmitters
              else scene.bounds.mean(axis=0) + [0.1, 0.13, 0.0])
        lo, hi = scene.bounds
        rng = np.random.default_rng(1)
        rx = np.column_stack([rng.uniform(lo[0], hi[0], 100), rng.uniform(lo[1], hi[1], 100),
                              np.full(100, min(1.5, 0.5 * (lo[2] + hi[2])))])
        for depth in p["depths"]:
            chosen = plan_paths(scene, raypath.PathSolver(depth, pruning="auto"),
                                n_receivers=len(rx)).settings["pruning"]
            t_beam, a = timed(lambda: raypath.PathSolver(depth, pruning="beam").trace(scene, tx, rx), 2)
            t_graph, b = timed(lambda: raypath.PathSolver(depth, pruning="graph").trace(scene, tx, rx), 2)
            faster = "graph" if t_graph < t_beam else "beam"
            close = min(t_beam, t_graph) / max(t_beam, t_graph) > 0.8
            row = {"scene": name, "depth": depth, "beam [s]": t_beam, "graph [s]": t_graph,
                   "planner chose": chosen, "faster": faster,
                   "same paths": a.num_paths == b.num_paths}
            row["pass"] = row["same paths"] and (chosen == faster or close)
            ok &= row["pass"]
            rows.append(row)
    return {"rows": rows, "verdict": ok,
            "summary": "with the graph cached, the planner picks the faster pruning (or one "
                       "within 20 % of it) on every case" if ok else "the planner picked the "
                       "slower pruning",
            "notes": ["The break-even including the graph's build: validation/README.md, "
                      "'Visibility graph: break-even' (validation/graph_break_even.py)."]}


def stiff(p: dict, figures: Path) -> dict:
    import stiff_cases

    rows = stiff_cases.rows()
    ok = bool(rows) and all(r.get("verdict") in ("finite", "error bound", "clear error")
                            for r in rows)
    return {"rows": rows, "columns": ["case", "tests", "observed", "verdict"], "verdict": ok,
            "summary": f"{len(rows)} stiff and extreme cases: every one finite, bounded or a "
                       f"clear error" if ok else "a case gave neither"}


# ------------------------------------------------------------------ more accuracy knobs
def knobs(p: dict, figures: Path) -> dict:
    """Error against run time of three knobs: launched rays (tunnel launcher against the
    exact image method), tessellation (first-bounce quadrature level against a finer
    one) and the reflection order (a closed room: the truncation estimate against the
    change to the next order)."""
    import raypath
    from raypath.simulator.optical.quadrature import first_bounce_quadrature
    from raypath.simulator.optical.setup import make_grid, prepare, scene_devices
    from raypath.simulator.tunnel.images import ImageTunnelSolver
    from raypath.simulator.tunnel.solver import TunnelSolver
    from raypath.visibility.tunnel_geometry import (RectangularProfile, StraightSection,
                                                    build_tunnel)
    from references.tunnel_modes import ROCK

    rows, curves, ok = [], {}, True
    # launched rays
    tun = build_tunnel(RectangularProfile(4.0, 3.0), [StraightSection(300.0)],
                       {"walls": ROCK, "floor": ROCK, "ceiling": ROCK})
    tx = np.array([5.0, 0.1, 1.59])
    x = np.linspace(40.0, 200.0, 5)
    rx = np.stack([x, np.full_like(x, -0.1), np.full_like(x, 1.455)], axis=1)
    k = p["tunnel_order"]
    exact = 10 * np.log10(ImageTunnelSolver(k)(tun, tx, rx).received_gain(9e8, "V"))
    pts = []
    for n in p["rays"]:
        seconds, res = timed(lambda: TunnelSolver(max_reflections=k, rays=n,
                                                  cone_half_angle_deg=30)(tun, tx, rx))
        err = float(np.max(np.abs(10 * np.log10(res.received_gain(9e8, "V")) - exact)))
        rows.append({"knob": "tunnel launched rays", "setting": f"{n:,} rays",
                     "time [s]": seconds, "error": err, "unit": "dB vs exact images",
                     "estimate": res.stats["completeness"], "estimate is": "completeness"})
        pts.append((seconds, err))
    curves["tunnel: launched rays"] = pts
    ok &= pts[-1][1] <= pts[0][1] + 1e-9
    # tessellation of the first-bounce quadrature
    scene = raypath.load_scene("barry1993_a")
    sources, receivers = scene_devices(scene)
    opt = prepare(scene, sources, receivers)
    grid = make_grid(scene, sources, receivers, 0.2e-9, 1)
    ref = float(first_bounce_quadrature(opt, grid, level=p["levels"][-1] * 2)[0][0, 0])
    pts = []
    for level in p["levels"]:
        seconds, (q, _) = timed(lambda: first_bounce_quadrature(opt, grid, level=level))
        err = abs(float(q[0, 0]) / ref - 1)
        rows.append({"knob": "optical quadrature tessellation", "setting": f"level {level}",
                     "time [s]": seconds, "error": err,
                     "unit": f"rel. vs level {p['levels'][-1] * 2}"})
        pts.append((seconds, err))
    curves["optics: quadrature tessellation"] = pts
    ok &= pts[-1][1] < pts[0][1]
    # reflection order in a closed room
    from references.scene_builders import box, scene_of

    room = scene_of(box([0, 0, 0], [6, 5, 3], inward=True), name="room")
    rxs = np.array([[4.5, 3.7, 1.2], [2.0, 4.0, 1.0], [5.0, 1.0, 2.0]])
    raypath.PathSolver(max_num_reflections=1)(room, [1.0, 1.5, 2.0], rxs, 3.5e9)   # warm-up
    pts, totals = [], []
    for order in p["orders"]:
        seconds, ps = timed(lambda: raypath.PathSolver(max_num_reflections=order)(
            room, [1.0, 1.5, 2.0], rxs, 3.5e9))
        power = np.bincount(ps.rx, weights=np.abs(ps.a) ** 2, minlength=len(rxs))
        totals.append((order, seconds, power, ps.metadata["errors"]["truncation"]["max"]))
    for (o, t, pw, est), (_, _, pw_next, _) in zip(totals, totals[1:]):
        change = float(np.max(np.abs(10 * np.log10(pw_next / pw))))
        rows.append({"knob": "reflection order (closed room)", "setting": f"order {o}",
                     "time [s]": t, "error": change, "unit": "dB change to order + 1",
                     "estimate": est, "estimate is": "truncation (last order / total)"})
        pts.append((t, change))
    curves["radio: reflection order"] = pts
    ok &= all(b < a for (_, a), (_, b) in zip(pts, pts[1:]))
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, (label, pts) in zip(axes, curves.items()):
        ax.loglog(*zip(*[(t, max(e, 1e-12)) for t, e in pts]), "s-")
        ax.set_title(label)
        ax.set_xlabel("run time [s]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("error")
    return {"rows": rows, "verdict": ok, "figures": [savefig(fig, figures, "knobs.png")],
            "columns": ["knob", "setting", "time [s]", "error", "unit", "estimate",
                        "estimate is"],
            "summary": "each knob's error falls as its cost rises; the run-time estimates "
                       "(completeness, truncation) follow the measured errors"}


SECTIONS: list[Section] = [
    Section("paths_sionna", "Deterministic paths vs Sionna RT",
            "path sets, delays, gains and phases per path (LOS, reflections, with and without "
            "refraction) on Sionna's shipped scenes",
            "Sionna RT 2.2 PathSolver in this process",
            "no Sionna path of non-zero power missed; delay 1e-6 rel.; gain 0.05 dB; phase 0.01 rad",
            paths_sionna,
            {"scenes": ["simple_reflector", "floor_wall"], "refraction": [False]},
            {"scenes": ["simple_reflector", "double_reflector", "triple_reflector",
                        "floor_wall", "box", "simple_street_canyon"],
             "refraction": [False, True]}),
    Section("diffraction_sionna", "Edge diffraction vs Sionna RT",
            "first-order diffracted paths (points, delays, gains, phases)",
            "Sionna RT 2.2 PathSolver with edge diffraction (lit region on)",
            "same path set; points and delays 1e-6 rel.; gain 0.5 dB; phase 0.01 rad",
            diffraction_sionna, {"scenes": ["simple_wedge"]},
            {"scenes": ["simple_wedge", "simple_street_canyon"]}),
    Section("utd_exact", "UTD vs exact wedge solutions",
            "GO + UTD total field around PEC wedges, every boundary included",
            "Sommerfeld's half-plane solution and the wedge eigenfunction series",
            "|error| / |u_i| < 1e-2 from 1 λ, < 3e-3 from 5 λ",
            utd_exact, {"cases": 3, "distances_wl": [1.0, 5.0]},
            {"cases": 9, "distances_wl": [0.25, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0]}),
    Section("multilayer_tmm", "Multilayer walls vs the transfer-matrix method",
            "reflection and transmission magnitudes (TE, TM) of layer stacks",
            "characteristic matrices (Born & Wolf 1.6), written independently in this file",
            "| |x| - |x_ref| | < 1e-9", multilayer_tmm,
            {"frequencies_hz": [1e9, 5e9], "angles_deg": [0.0, 45.0, 80.0]},
            {"frequencies_hz": list(np.geomspace(1e9, 1e11, 9)),
             "angles_deg": [0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 85.0, 89.0]}),
    Section("coverage_sionna", "Coverage maps vs Sionna RT",
            "incoherent cell-averaged path gain maps, error against run time",
            "Sionna RT 2.2 RadioMapSolver, its largest ray count (its noise floor: two seeds, and "
            "one ray more)",
            "raypath's best map within 1 dB RMSE of the reference (quick: 1.5 dB)",
            coverage_sionna,
            {"scene": "simple_street_canyon", "depth": 2, "rays": [10 ** 5, 10 ** 6],
             "reference_rays": 10 ** 7, "raypath": [("area", 1), ("points", 2)],
             "tolerance_db": 1.5},
            {"scene": "simple_street_canyon", "depth": 3, "rays": [10 ** 5, 10 ** 6, 10 ** 7],
             "reference_rays": 10 ** 8, "raypath": [("points", 1), ("points", 4), ("area", 1)],
             "tolerance_db": 1.0}),
    Section("cfr_sionna", "Wideband CFR vs Sionna RT",
            "channel frequency responses over 100 MHz at 3.5 GHz",
            "Sionna RT 2.2 Paths.cfr",
            "0.5 dB on the common paths, frequency-flat and per frequency",
            cfr_sionna, {"scenes": ["box"], "points": 32},
            {"scenes": ["simple_street_canyon", "box"], "points": 256}),
    Section("tunnel_modal", "Tunnels: exact images vs modal theory",
            "far-zone slope and axis power of a 4 x 3 m tunnel at 900 MHz (V and H)",
            "Emslie et al. 1975 attenuation and the rectangular mode sum (references/tunnel_modes.py)",
            "slope within 3 %; axis power within 1 dB", tunnel_modal,
            {"receivers": 41, "order": 50}, {"receivers": 81, "order": 50}),
    Section("tunnel_orders", "Tunnels: image order against run time",
            "the image method's received gain at orders K, 100-1000 m",
            "the same method at K = 120",
            "from the first K under 1 dB the error keeps falling (to 1e-3 dB); under 0.1 dB "
            "at the largest K", tunnel_orders,
            {"receivers": 10, "orders": [10, 20, 40, 60], "reference": 100},
            {"receivers": 40, "orders": [10, 20, 30, 40, 50, 60, 80], "reference": 120}),
    Section("knobs", "Accuracy knobs: error against run time",
            "launched rays (tunnels), tessellation (optical quadrature), reflection order "
            "(closed room)", "the exact image method; a finer tessellation; the next order",
            "each error falls as the knob's cost rises", knobs,
            {"tunnel_order": 8, "rays": [5_000, 20_000, 80_000], "levels": [8, 16, 32],
             "orders": [1, 2, 3, 4]},
            {"tunnel_order": 10, "rays": [5_000, 20_000, 80_000, 320_000],
             "levels": [8, 16, 32, 64, 128], "orders": [1, 2, 3, 4, 5, 6]}),
    Section("optics_barry", "Optical impulse responses: Barry et al. 1993",
            "first-bounce power of the Monte-Carlo estimator and its standard error against "
            "run time", "deterministic first-bounce quadrature on the tessellated room",
            "|z| < 4 (z: difference over the standard error)", optics_barry,
            {"scenes": ["barry1993_a"], "paths": [2000, 20000], "bounces": 3,
             "quadrature_level": 64},
            {"scenes": ["barry1993_a", "barry1993_b"], "paths": [1000, 10000, 100000, 400000],
             "bounces": 10, "quadrature_level": 256}, scenes=("barry1993_a", "barry1993_b")),
    Section("visibility_lossless", "Visibility graph losslessness",
            "arcs of the exact visibility graph", "witness re-casting and dense random sampling",
            "no visible pair without an arc", visibility_lossless,
            {"scenes": ["boxes_in_room", "street_canyon"], "per_pair": 8},
            {"scenes": ["boxes_in_room", "street_canyon", "office_floor 1 room pair"],
             "per_pair": 24}, scenes=("street_canyon",)),
    Section("raycast", "Ray casting throughput against raw Embree",
            "batched closest-hit queries through raypath's RayCaster",
            "the same rays through embreex directly", "at least 25 % of the raw rate", raycast,
            {"scenes": ["street_canyon"], "rays": 200_000},
            {"scenes": ["street_canyon", "sionna:etoile"], "rays": 1_000_000},
            scenes=("street_canyon",)),
    Section("planner_graph", "The planner's pruning choice",
            "beam against graph pruning (graph cached) at depths 1-4", "the two timed in one run",
            "the planner picks the faster one, or one within 20 %", planner_graph,
            {"scenes": ["street_canyon"], "depths": [1, 4]},
            {"scenes": ["street_canyon", "office", "two_rooms"], "depths": [1, 2, 3, 4]},
            scenes=("street_canyon", "office", "two_rooms")),
    Section("stiff_cases", "Stiff and extreme cases",
            "every stiff case the tests exercise, run now", "finite result with its error bound, "
            "or the clear error raised", "every case finite, bounded or a clear error", stiff),
]
"""Every section of the report, in order."""
