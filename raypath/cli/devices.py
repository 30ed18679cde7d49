"""Radio devices from the command line: positions or scene device names, lines and grids.

``--tx X,Y,Z|NAME`` and ``--rx X,Y,Z|NAME`` take a position [m] or the name of a device
of the scene file; ``--rx-file``, ``--rx-line`` and ``--rx-grid`` add receivers; with
none of them the scene's own devices are used. Positions inside closed objects,
below the floor or outside the scene are reported as warnings.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from raypath.cli.common import parse_count, parse_vector
from raypath.simulator.errors import RaypathError

MAX_RECEIVERS = 1_000_000
"""Most receivers a line or grid may give."""


def _position(text: str, option: str, devices, kind: str) -> tuple[list[float], str]:
    by_name = {d.name: d for d in devices}
    if text in by_name:
        return list(by_name[text].position), text
    if not any(ch.isdigit() for ch in text) and "," not in text:
        names = ", ".join(by_name) or "none"
        raise RaypathError(f"{option} {text!r}: no {kind} of that name in the scene "
                           f"(its {kind}s: {names}); or give X,Y,Z in metres")
    return parse_vector(text, option), text


def transmitters(scene, specs: str | list[str] | None, many: bool = False
                 ) -> tuple[np.ndarray, list[str]]:
    """Transmitter positions (n, 3) [m] and their labels, from ``--tx`` or the scene."""
    if isinstance(specs, str):
        specs = [specs]
    if specs:
        got = [_position(t, "--tx", scene.transmitters, "transmitter") for t in specs]
        return np.array([g[0] for g in got], dtype=np.float64), [g[1] for g in got]
    if not scene.transmitters:
        raise RaypathError("give --tx X,Y,Z (the scene has no transmitter)")
    devices = scene.transmitters if many else scene.transmitters[:1]
    return (np.array([d.position for d in devices], dtype=np.float64),
            [d.name for d in devices])


def parse_rx_line(text: str) -> np.ndarray:
    """``"X0,Y0,Z0:X1,Y1,Z1:N"`` -> (N, 3) receivers evenly spaced from the first point to
    the second (both included)."""
    parts = text.split(":")
    if len(parts) != 3:
        raise RaypathError(f"--rx-line {text!r}: expected X0,Y0,Z0:X1,Y1,Z1:N")
    p0 = np.array(parse_vector(parts[0], "--rx-line"))
    p1 = np.array(parse_vector(parts[1], "--rx-line"))
    n = parse_count(parts[2], "--rx-line", 1, MAX_RECEIVERS, text)
    t = np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(1)
    return p0[None, :] + t[:, None] * (p1 - p0)[None, :]


def parse_rx_grid(text: str) -> np.ndarray:
    """``"XMIN,YMIN,XMAX,YMAX:NX,NY:Z"`` -> (NX NY, 3) receivers, rows of constant y."""
    parts = text.split(":")
    if len(parts) != 3:
        raise RaypathError(f"--rx-grid {text!r}: expected XMIN,YMIN,XMAX,YMAX:NX,NY:Z")
    x0, y0, x1, y1 = parse_vector(parts[0], "--rx-grid", 4, "XMIN,YMIN,XMAX,YMAX [m]")
    counts = parts[1].split(",")
    if len(counts) != 2:
        raise RaypathError(f"--rx-grid {text!r}: expected NX,NY counts")
    nx = parse_count(counts[0], "--rx-grid", 1, MAX_RECEIVERS, text)
    ny = parse_count(counts[1], "--rx-grid", 1, MAX_RECEIVERS, text)
    if nx * ny > MAX_RECEIVERS:
        raise RaypathError(f"--rx-grid {text!r}: {nx * ny:,} receivers exceed "
                           f"{MAX_RECEIVERS:,}")
    try:
        z = float(parts[2])
    except ValueError:
        raise RaypathError(f"--rx-grid {text!r}: Z must be a height in metres") from None
    if not (np.isfinite(z) and x1 >= x0 and y1 >= y0):
        raise RaypathError(f"--rx-grid {text!r}: need XMIN <= XMAX, YMIN <= YMAX and a "
                           f"finite Z [m]")
    gx, gy = np.meshgrid(np.linspace(x0, x1, nx), np.linspace(y0, y1, ny), indexing="xy")
    return np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)])


def receivers(scene, rx: list[str] | None, rx_file: Path | None = None,
              rx_line: str | None = None, rx_grid: str | None = None
              ) -> tuple[np.ndarray, list[str]]:
    """Receiver positions (n, 3) [m] and labels from the options, else the scene's."""
    from raypath.simulator.io.paths_io import read_points_csv

    points, labels = [], []
    for r in rx or []:
        p, label = _position(r, "--rx", scene.receivers, "receiver")
        points.append(p)
        labels.append(label)
    if rx_file is not None:
        if not Path(rx_file).is_file():
            raise RaypathError(f"--rx-file {str(rx_file)!r}: no such file")
        pts = read_points_csv(rx_file)
        points.extend(pts.tolist())
        labels.extend(f"{Path(rx_file).name}:{k + 1}" for k in range(len(pts)))
    for option, text, parse in (("--rx-line", rx_line, parse_rx_line),
                                ("--rx-grid", rx_grid, parse_rx_grid)):
        if text is not None:
            pts = parse(text)
            points.extend(pts.tolist())
            labels.extend(f"{option[2:]}[{k}]" for k in range(len(pts)))
    if not points:
        if not scene.receivers:
            raise RaypathError("give --rx X,Y,Z, --rx-file, --rx-line or --rx-grid (the scene "
                               "has no receiver)")
        points = [list(d.position) for d in scene.receivers]
        labels = [d.name for d in scene.receivers]
    return np.asarray(points, dtype=np.float64), labels
