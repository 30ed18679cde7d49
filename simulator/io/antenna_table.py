"""Reader of antenna pattern tables (CSV) into :class:`raypath.physics.antennas.TablePattern`.

Format: lines starting with ``#`` are comments; a header line names the columns
``theta_deg, phi_deg, gain_theta_dbi, gain_phi_dbi`` and optionally
``phase_theta_deg, phase_phi_deg``; one row per grid point of a full
(theta, phi) grid, in any order. ``theta`` is the zenith angle from the antenna's
local +z, ``phi`` the azimuth from +x towards +y [deg]; gains in dBi of the
theta- and phi-polarised far-field components (``|C|^2``, linear, is the gain),
phases [deg] default 0.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from raypath.physics.antennas import TablePattern
from raypath.simulator.errors import RaypathError

REQUIRED = ("theta_deg", "phi_deg", "gain_theta_dbi", "gain_phi_dbi")


def read_pattern_table(path: str | Path) -> TablePattern:
    """The :class:`TablePattern` of a CSV table (see the module docstring); clear errors."""
    p = Path(path)
    if not p.is_file():
        raise RaypathError(f"antenna pattern table not found: {p}")
    lines = [ln for ln in p.read_text(encoding="utf-8").splitlines()
             if ln.strip() and not ln.lstrip().startswith("#")]
    if len(lines) < 2:
        raise RaypathError(f"{p}: antenna table needs a header and rows")
    header = [h.strip() for h in lines[0].split(",")]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise RaypathError(f"{p}: antenna table lacks columns {missing} (header {header})")
    try:
        data = np.loadtxt(io.StringIO("\n".join(lines[1:])), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise RaypathError(f"{p}: cannot parse antenna table: {exc}") from None
    if data.shape[1] != len(header) or not np.all(np.isfinite(data)):
        raise RaypathError(f"{p}: every row needs {len(header)} finite numbers")
    col = {h: data[:, i] for i, h in enumerate(header)}
    theta, phi = np.unique(col["theta_deg"]), np.unique(col["phi_deg"])
    it = np.searchsorted(theta, col["theta_deg"])
    ip = np.searchsorted(phi, col["phi_deg"])
    if len(data) != len(theta) * len(phi) or len(set(zip(it.tolist(), ip.tolist()))) != len(data):
        raise RaypathError(f"{p}: rows must cover a full theta x phi grid once "
                           f"({len(theta)} x {len(phi)} points, {len(data)} rows)")
    tables = []
    for pol in ("theta", "phi"):
        g = np.empty((len(theta), len(phi)))
        ph = np.zeros((len(theta), len(phi)))
        g[it, ip] = col[f"gain_{pol}_dbi"]
        if f"phase_{pol}_deg" in col:
            ph[it, ip] = col[f"phase_{pol}_deg"]
        tables.append(np.sqrt(10.0 ** (g / 10.0)) * np.exp(1j * np.radians(ph)))
    try:
        return TablePattern(np.radians(theta), np.radians(phi), tables[0], tables[1],
                            name=Path(p).name)
    except ValueError as exc:
        raise RaypathError(f"{p}: {exc}") from None
