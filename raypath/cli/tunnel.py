"""``raypath tunnel TUNNEL.yaml``: propagation along a straight or curved tunnel.

Example::

    raypath tunnel tunnel_straight_rect --frequency 9e8 --tx 5,0,1.5 \\
        --rx-line 20,0,1.5:500,0,1.5:49 --antenna iso:V --out out/tunnel

``--method`` (:mod:`raypath.simulator.tunnel.method`): ``auto`` picks the exact image
method where the walls are flat and straight, ray launching (exact-path refinement,
:mod:`raypath.simulator.tunnel.solver`) where they curve, and the hybrid ray-mode model
(:mod:`raypath.simulator.tunnel.hybrid`) for receivers beyond the transition on curved
walls; ``image``, ``rays`` and ``hybrid`` force one. No visibility graph is built.

Writes into ``--out``: ``paths.npz`` and ``paths.json`` (the deterministic solver's
schemas; the JSON list shortened for big runs; image and rays), ``axis_power.csv``
(``distance_m``, ``path_gain_db``; hybrid adds ``method``), ``cir.csv`` (the paths of
one receiver, or its modal arrivals at their group delays), ``modes.csv`` (hybrid),
``tunnel.png`` and ``summary.json`` (the method and why, the completeness estimate,
the transition and continuity data).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from raypath.cli import options as opt
from raypath.cli.common import (Report, check_number, out_folder, parse_count, parse_frequency,
                                parse_vector, progress_bar, user_errors)
from raypath.cli.devices import parse_rx_line
from raypath.simulator.errors import RaypathError


def parse_point(text: str, option: str) -> np.ndarray:
    return np.array(parse_vector(text, option))


def parse_rx_axis(text: str, tun) -> np.ndarray:
    """``"S0:S1:N"`` or ``"S0:S1:N:Y,Z"`` -> (N, 3) receivers along the tunnel axis from arc
    length S0 to S1 [m], at lateral offset Y (to the left) and height Z [m] (default:
    on the axis)."""
    parts = text.split(":")
    if len(parts) not in (3, 4):
        raise RaypathError(f"--rx-axis {text!r}: expected S0:S1:N or S0:S1:N:Y,Z")
    try:
        s0, s1 = float(parts[0]), float(parts[1])
        yz = [float(v) for v in parts[3].split(",")] if len(parts) == 4 else None
    except ValueError:
        raise RaypathError(f"--rx-axis {text!r}: expected numbers S0:S1:N[:Y,Z]") from None
    n = parse_count(parts[2], "--rx-axis", 1, 100_000, text)
    if not (math.isfinite(s0) and math.isfinite(s1)) or \
            (yz is not None and (len(yz) != 2 or not all(math.isfinite(v) for v in yz))):
        raise RaypathError(f"--rx-axis {text!r}: need finite S0, S1 [m] and Y,Z [m]")
    s = np.linspace(s0, s1, n) if n > 1 else np.array([s0])
    if np.any(s < 0) or np.any(s > tun.length):
        raise RaypathError(f"--rx-axis {text!r}: arc lengths must lie in [0, {tun.length:g}] m")
    pts, tan = tun.axis_point(s)
    if yz is not None:
        left = np.stack([-tan[:, 1], tan[:, 0], np.zeros_like(s)], axis=1)
        pts = pts + yz[0] * left
        pts[:, 2] = yz[1]
    return pts


def tunnel(
    tunnel_file: Annotated[str, typer.Argument(
        metavar="TUNNEL", help="Tunnel description file, or a shipped tunnel name "
                               "(tunnel_straight_rect, tunnel_straight_circ, tunnel_curved, "
                               "tunnel_curved_circ, tunnel_metro_arched).")],
    tx: opt.Tx = None,
    rx: opt.Rx = None,
    rx_line: opt.RxLine = None,
    rx_axis: Annotated[str | None, typer.Option(
        "--rx-axis", metavar="S0:S1:N[:Y,Z]",
        help="N receivers along the (curved) axis, arc lengths S0..S1 [m], at lateral offset "
             "Y and height Z [m].")] = None,
    frequency: opt.Frequency = "9e8",
    method: Annotated[str, typer.Option(
        "--method", metavar="auto|image|rays|hybrid",
        help="auto (default): the exact image method where the walls are flat and "
             "straight, rays where they curve, rays then modes (hybrid) for receivers "
             "beyond the transition on curved walls.")] = "auto",
    max_reflections: Annotated[int | None, typer.Option(
        "--max-reflections", min=0, max=200,
        help="Most reflections per path [0-200] (default 60 for the image method, 30 "
             "for rays).")] = None,
    rays: Annotated[int | None, typer.Option(
        "--rays", min=1, max=50_000_000,
        help="Launched rays (Hammersley set) [1-5e7]; default from the farthest receiver "
             "rays must reach: 4 Omega L^2 / (cross-section area), at most 4e6.")] = None,
    transition: Annotated[float | None, typer.Option(
        "--transition", metavar="M",
        help="Hybrid: distance along the axis from the transmitter where modes take over "
             "[m] (default D^2 / lambda, D the width or diameter).")] = None,
    modes: Annotated[int, typer.Option(
        "--modes", min=2, max=400, help="Hybrid: number of modes [2-400].")] = 60,
    aperture_rays: Annotated[int | None, typer.Option(
        "--aperture-rays", min=1000, max=50_000_000,
        help="Hybrid: rays of the projection on the modes (default 1e5 or --rays); the "
             "summary's aperture_error says whether they suffice.")] = None,
    antenna: Annotated[str, typer.Option(
        "--antenna", metavar="iso:V|iso:H",
        help="Isotropic antennas at both ends, V or H polarised.")] = "iso:V",
    cone: Annotated[float | None, typer.Option(
        "--cone", help="Launch cone half-angle about the axis, both ways [deg] (0-180]; "
                       "default 20 (180: the whole sphere).")] = None,
    min_power_db: Annotated[float | None, typer.Option(
        "--min-power-db", help="Stop rays whose reflection loss exceeds this [dB] (e.g. -60); "
                               "default: no threshold.")] = None,
    cir_rx: Annotated[int | None, typer.Option(
        "--cir-rx", help="Receiver index for cir.csv and the CIR panel (default: the "
                         "last).")] = None,
    budget: opt.Budget = None,
    out: Annotated[Path, typer.Option("--out", metavar="DIR",
                                      help="Output folder (created).")] = Path("tunnel-out"),
    as_json: opt.Json = False,
) -> None:
    """Paths, received power along the axis and the CIR of a tunnel: the exact image
    method (flat straight walls), ray launching with exact-path refinement (curved
    walls), or rays then modes (hybrid, far receivers on curved walls)."""
    from raypath.simulator.io.tunnel_file import load_tunnel
    from raypath.simulator.io.tunnel_io import write_hybrid_results, write_tunnel_results
    from raypath.simulator.tunnel.method import plan_tunnel

    report = Report("tunnel", as_json)
    with user_errors():
        f = parse_frequency(frequency)
        pattern, _, pol = antenna.partition(":")
        pol = (pol or "V").upper()
        if pattern != "iso" or pol not in ("V", "H"):
            raise RaypathError(f"--antenna {antenna!r}: tunnels use isotropic antennas, "
                               f"iso:V or iso:H")
        check_number(cone, "--cone", "deg", 0.0, 180.0, low_open=True)
        check_number(min_power_db, "--min-power-db", "dB", high=0.0)
        check_number(budget, "--budget", "s", 0.0, low_open=True)
        folder = out_folder(out)
        with report.stage("load"):
            tun, info = load_tunnel(tunnel_file)
        tx_p = _tunnel_transmitter(tx, info)
        rxs = _tunnel_receivers(rx, rx_line, rx_axis, tun, info)
        k_rx = rxs.shape[0] - 1 if cir_rx is None else cir_rx
        if not 0 <= k_rx < rxs.shape[0]:
            raise RaypathError(f"--cir-rx {cir_rx}: must lie in [0, {rxs.shape[0] - 1}]")
        report.warn_all(info["warnings"])
        for mat in tun.materials.values():
            report.warn_all(mat.validity_warnings(f))
        check_number(transition, "--transition", "m", 0.0, low_open=True)
        plan = plan_tunnel(tun, tx_p, rxs, f, method, max_reflections=max_reflections,
                           rays=rays, cone_half_angle_deg=cone, transition_m=transition)
        with progress_bar(f"tunnel {info['name']}") as progress:
            result = plan.run(tun, tx_p, rxs, f, progress=progress, budget_s=budget,
                              min_power_db=min_power_db, n_modes=modes,
                              aperture_rays=aperture_rays)
        report.facts(result.stats)
        meta = {"tunnel_file": info["file"], "name": info["name"]}
        with report.stage("output"):
            try:
                if plan.method == "hybrid":
                    files = write_hybrid_results(folder, result, tun, tx_p, f, pol, k_rx,
                                                 info["name"])
                else:
                    files = write_tunnel_results(folder, result, f, pol, k_rx, metadata=meta)
            except OSError as exc:
                raise RaypathError(f"--out {str(out)!r}: cannot write the results "
                                   f"({exc.strerror or exc})") from None
        report.files += [str(p) for p in files.values()]
    fields = _summary(plan, result, rxs.shape[0], report, k_rx)
    for path in files.values():
        report.say(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
    report.finish(folder, tunnel=info["name"], frequency_hz=f, polarization=pol, **fields)


RUN_FACTS = ("plan", "timings_s", "errors")
"""Stats keys summary.json holds at its top level (:meth:`Report.facts`)."""


def _summary(plan, result, n_rx: int, report: Report, report_cir: int) -> dict:
    """Say what ran and how complete it is; the fields of summary.json."""
    from raypath.simulator.io.paths_io import shortened_note
    from raypath.simulator.io.tunnel_io import MAX_SAVED_REFLECTIONS

    fields: dict = {"method": plan.to_dict()}
    report.say(f"method {plan.method}: {plan.reason}")
    if plan.method == "hybrid":
        st = result.stats
        near = int(np.sum(result.method == "rays"))
        cont = result.continuity
        report.say(f"{near} receivers by rays, {n_rx - near} by {result.modes.beta.size} modes "
                   f"beyond {result.transition_m:.1f} m, in {st['t_total_s']:.1f} s; rays and "
                   f"modes differ by {_fmt_db(cont.get('window_difference_db_V'))} (V) / "
                   f"{_fmt_db(cont.get('window_difference_db_H'))} (H) of cross-section "
                   f"power over {cont['window_m'][0]:.0f}-{cont['window_m'][1]:.0f} m")
        report.warn_all(st.get("warnings", []) + result.ray_paths.stats.get("warnings", []))
        fields.update(transition_m=result.transition_m, continuity=cont,
                      receivers_by_method={"rays": near, "modes": n_rx - near},
                      modes={"count": int(result.modes.beta.size),
                             "attenuation_db_per_m":
                                 result.modes.attenuation_db_per_m[:10].tolist(),
                             "polarization": result.modes.polarization()[:10].tolist()},
                      completeness=result.ray_paths.stats.get("completeness"),
                      stats={k: v for k, v in st.items() if k not in ("ray_stats", "warnings",
                                                                     *RUN_FACTS)},
                      ray_stats={k: v for k, v in result.ray_paths.stats.items()
                                 if k != "warnings"})
        return fields
    st = result.stats
    counts = np.bincount(result.rx, minlength=n_rx)
    if plan.method == "image":
        report.say(f"{result.num_paths} paths to {n_rx} receivers (image method, complete: "
                   f"{counts[0]} per receiver up to {plan.max_reflections} reflections) in "
                   f"{st.get('t_total_s', 0.0):.1f} s")
    else:
        report.say(f"{result.num_paths} paths to {n_rx} receivers "
                   f"({st.get('candidates', 0)} candidates from {plan.rays} rays, "
                   f"{st.get('merged_duplicates', 0)} duplicates merged, "
                   f"{st.get('not_converged', 0)} not converged) in "
                   f"{st.get('t_total_s', 0.0):.1f} s; estimated completeness "
                   f"{st.get('completeness', float('nan')):.3f}")
    report.warn_all(st.get("warnings", []))
    if np.any(counts == 0):
        report.warn(f"{int(np.sum(counts == 0))} of {n_rx} receivers got no path "
                    f"(raise --rays or --max-reflections)")
    k = int(np.max(result.num_interactions, initial=0)) if result.num_paths else 0
    if plan.method == "image" and result.num_paths * max(k, 1) > MAX_SAVED_REFLECTIONS:
        saved = int(counts[report_cir])
        report.warn(f"paths.npz and paths.json hold receiver {report_cir}'s {saved} paths "
                    f"only ({result.num_paths:,} paths x {k} reflections exceed "
                    f"{MAX_SAVED_REFLECTIONS:.0e} entries); axis_power.csv has every receiver")
        fields["saved_receivers"] = [int(report_cir)]
    else:
        report.warn_all([shortened_note(result.num_paths)])
    fields.update(paths=result.num_paths, paths_per_receiver=counts.tolist(),
                  completeness=st.get("completeness"),
                  stats={k: v for k, v in st.items() if k not in ("warnings", *RUN_FACTS)})
    return fields


def _fmt_db(x) -> str:
    return "n/a" if x is None else f"{x:+.2f} dB"


def _tunnel_transmitter(tx: str | None, info: dict) -> np.ndarray:
    """``--tx`` [m], else the tunnel file's first transmitter."""
    if tx is not None:
        devices = {d["name"]: d["position"] for d in info.get("transmitters", [])}
        if tx in devices:
            return np.asarray(devices[tx], dtype=np.float64)
        return parse_point(tx, "--tx")
    if info.get("transmitters"):
        return np.asarray(info["transmitters"][0]["position"], dtype=np.float64)
    raise RaypathError("give --tx X,Y,Z (the tunnel file has no transmitter)")


def _tunnel_receivers(rx, rx_line, rx_axis, tun, info: dict | None = None) -> np.ndarray:
    """Receivers [m] of ``--rx`` (X,Y,Z or a receiver of the tunnel file), ``--rx-line``
    and ``--rx-axis``, else the tunnel file's receivers."""
    named = {d["name"]: d["position"] for d in (info or {}).get("receivers", [])}
    parts = [np.array([named[r] if r in named else parse_vector(r, "--rx") for r in rx],
                      dtype=np.float64)] if rx else []
    if rx_line is not None:
        parts.append(parse_rx_line(rx_line))
    if rx_axis is not None:
        parts.append(parse_rx_axis(rx_axis, tun))
    if not parts and named:
        parts.append(np.array(list(named.values()), dtype=np.float64))
    if not parts:
        raise RaypathError("give --rx X,Y,Z, --rx-line X0,Y0,Z0:X1,Y1,Z1:N or "
                           "--rx-axis S0:S1:N[:Y,Z] (the tunnel file has no receiver)")
    return np.concatenate(parts).reshape(-1, 3)
