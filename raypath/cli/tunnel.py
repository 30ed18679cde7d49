"""``raypath tunnel TUNNEL.yaml``: propagation along a straight or curved tunnel.

Example::

    raypath tunnel tunnel_straight_rect --frequency 9e8 --tx 5,0,1.5 \\
        --rx-line 20,0,1.5:500,0,1.5:49 --max-reflections 30 --rays 100000 \\
        --polarization V --out out/tunnel

Writes ``paths.json`` (the deterministic solver's schema), ``axis_power.csv``
(``distance_m``, ``path_gain_db``), ``cir.csv`` (the paths of one receiver) and
``tunnel.png`` into ``--out``. The tunnel engine (:mod:`raypath.simulator.tunnel.solver`) launches
rays on a Hammersley set, captures them with reception spheres, refines every
candidate to an exact path and merges duplicates; no visibility graph is built.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from raypath.cli.common import err_console, out_console, parse_vector, progress_bar, user_errors
from raypath.simulator.errors import RaypathError


def parse_point(text: str, option: str) -> np.ndarray:
    return np.array(parse_vector(text, option))


def parse_rx_line(text: str) -> np.ndarray:
    """``"X0,Y0,Z0:X1,Y1,Z1:N"`` -> (N, 3) receivers evenly spaced from the first point to
    the second (both included)."""
    parts = text.split(":")
    if len(parts) != 3:
        raise RaypathError(f"--rx-line {text!r}: expected X0,Y0,Z0:X1,Y1,Z1:N")
    p0 = parse_point(parts[0], "--rx-line")
    p1 = parse_point(parts[1], "--rx-line")
    try:
        n = int(parts[2])
    except ValueError:
        raise RaypathError(f"--rx-line {text!r}: N must be an integer, got {parts[2]!r}") from None
    if not 1 <= n <= 100_000:
        raise RaypathError(f"--rx-line {text!r}: N must lie in [1, 100000], got {n}")
    t = np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(1)
    return p0[None, :] + t[:, None] * (p1 - p0)[None, :]


def parse_rx_axis(text: str, tun) -> np.ndarray:
    """``"S0:S1:N"`` or ``"S0:S1:N:Y,Z"`` -> (N, 3) receivers along the tunnel axis from arc
    length S0 to S1 [m], at lateral offset Y (to the left) and height Z [m] (default:
    on the axis)."""
    parts = text.split(":")
    if len(parts) not in (3, 4):
        raise RaypathError(f"--rx-axis {text!r}: expected S0:S1:N or S0:S1:N:Y,Z")
    try:
        s0, s1, n = float(parts[0]), float(parts[1]), int(parts[2])
        yz = [float(v) for v in parts[3].split(",")] if len(parts) == 4 else None
    except ValueError:
        raise RaypathError(f"--rx-axis {text!r}: expected numbers S0:S1:N[:Y,Z]") from None
    if not (math.isfinite(s0) and math.isfinite(s1)) or not 1 <= n <= 100_000 or \
            (yz is not None and (len(yz) != 2 or not all(math.isfinite(v) for v in yz))):
        raise RaypathError(f"--rx-axis {text!r}: need finite S0, S1 [m], 1 <= N <= 100000 "
                           f"and Y,Z [m]")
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
        metavar="TUNNEL.yaml", help="Tunnel description file, or a shipped tunnel name "
                                    "(tunnel_straight_rect, tunnel_straight_circ, tunnel_curved).")],
    frequency: Annotated[float, typer.Option("--frequency", help="Frequency \\[Hz].")],
    tx: Annotated[str, typer.Option("--tx", help="Transmitter X,Y,Z \\[m].")],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    rx_line: Annotated[str | None, typer.Option(
        "--rx-line", help="Receivers X0,Y0,Z0:X1,Y1,Z1:N, N points from the first to the "
                          "second, both included \\[m].")] = None,
    rx_axis: Annotated[str | None, typer.Option(
        "--rx-axis", help="Receivers along the (curved) axis instead: S0:S1:N[:Y,Z], arc "
                          "lengths S0..S1 \\[m], lateral offset Y and height Z \\[m].")] = None,
    max_reflections: Annotated[int, typer.Option(
        "--max-reflections", help="Maximum reflections per path.")] = 30,
    rays: Annotated[int, typer.Option(
        "--rays", help="Launched rays (Hammersley set). A path of length L needs about "
                       "Omega L^2 / (cross-section area) rays to be found.")] = 100_000,
    polarization: Annotated[str, typer.Option(
        "--polarization", help="V or H (isotropic antennas at both ends).")] = "V",
    cone: Annotated[float | None, typer.Option(
        "--cone", help="Launch cone half-angle about the axis, both ways \\[deg]; "
                       "default: the whole sphere.")] = None,
    min_power_db: Annotated[float | None, typer.Option(
        "--min-power-db", help="Stop rays whose reflection loss exceeds this \\[dB] "
                               "(e.g. -60); default: no threshold.")] = None,
    cir_rx: Annotated[int | None, typer.Option(
        "--cir-rx", help="Receiver index for cir.csv (default: the last).")] = None,
) -> None:
    """Paths, received power along the axis and the CIR of a tunnel (ray launching with
    exact-path refinement)."""
    from raypath.simulator.io.tunnel_file import load_tunnel
    from raypath.simulator.io.tunnel_io import write_tunnel_results
    from raypath.simulator.tunnel.solver import TunnelSolver

    with user_errors():
        if not (math.isfinite(frequency) and frequency > 0):
            raise RaypathError(f"--frequency {frequency:g}: must be a positive, finite "
                               f"frequency in Hz")
        pol = polarization.upper()
        if pol not in ("V", "H"):
            raise RaypathError(f"--polarization {polarization!r}: use V or H")
        if cone is not None and not (0 < cone <= 180):
            raise RaypathError(f"--cone {cone:g}: must lie in (0, 180] degrees")
        if not 0 <= max_reflections <= 200:
            raise RaypathError(f"--max-reflections {max_reflections}: must lie in [0, 200]")
        if not 1 <= rays <= 50_000_000:
            raise RaypathError(f"--rays {rays}: must lie in [1, 5e7]")
        tx_p = parse_point(tx, "--tx")
        if (rx_line is None) == (rx_axis is None):
            raise RaypathError("give exactly one of --rx-line X0,Y0,Z0:X1,Y1,Z1:N and "
                               "--rx-axis S0:S1:N[:Y,Z]")
        tun, info = load_tunnel(tunnel_file)
        rxs = parse_rx_line(rx_line) if rx_line is not None else parse_rx_axis(rx_axis, tun)
        k_rx = rxs.shape[0] - 1 if cir_rx is None else cir_rx
        if not 0 <= k_rx < rxs.shape[0]:
            raise RaypathError(f"--cir-rx {cir_rx}: must lie in [0, {rxs.shape[0] - 1}]")
        for w in info["warnings"]:
            err_console.print(f"[yellow]warning:[/] {w}", highlight=False, soft_wrap=True)
        seen: set[str] = set()
        for mat in tun.materials.values():
            for w in mat.validity_warnings(frequency):
                if w not in seen:
                    seen.add(w)
                    err_console.print(f"[yellow]warning:[/] {w}", highlight=False,
                                      soft_wrap=True)
        solver = TunnelSolver(max_reflections=max_reflections, rays=rays,
                              cone_half_angle_deg=cone, min_power_db=min_power_db)
        with progress_bar(f"tunnel {info['name']}") as progress:
            result = solver(tun, tx_p, rxs, frequency_hz=frequency,
                            progress=progress)
        try:
            files = write_tunnel_results(out, result, frequency, pol, k_rx,
                                         metadata={"tunnel_file": info["file"],
                                                   "name": info["name"]})
        except OSError as exc:
            raise RaypathError(f"--out {str(out)!r}: cannot write the results "
                               f"({exc.strerror or exc})") from None
    st = result.stats
    out_console.print(f"{result.num_paths} paths to {rxs.shape[0]} receivers "
                      f"({st.get('candidates', 0)} candidates from {rays} rays, "
                      f"{st.get('merged_duplicates', 0)} duplicates merged, "
                      f"{st.get('not_converged', 0)} not converged) in "
                      f"{st.get('t_total_s', 0.0):.1f} s", highlight=False)
    for w in st.get("warnings", []):
        err_console.print(f"[yellow]warning:[/] {w}", highlight=False, soft_wrap=True)
    for key in ("paths", "axis", "cir", "plot"):
        out_console.print(f"wrote {files[key]}", highlight=False)
