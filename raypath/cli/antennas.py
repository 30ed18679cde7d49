"""``--antenna PATTERN[:POL]|CSV``: an antenna from the command line."""

from __future__ import annotations

from pathlib import Path

from raypath.simulator.errors import RaypathError

POLARIZATIONS = ("V", "H", "+45", "-45")


def antenna_option(spec: str | None, base_dir: Path | None, option: str = "--antenna"):
    """``iso``, ``tr38901:+45`` (a registered pattern with a linear polarisation, V by
    default) or a pattern table CSV (both polarisations in the table)."""
    from raypath.physics.antennas import PATTERNS, Antenna
    from raypath.simulator.io.wideband_io import antenna_from_spec

    if spec is None:
        return Antenna()
    pattern, sep, pol = spec.partition(":")
    if pattern in PATTERNS.names():
        pol = pol or "V"
        if pol not in POLARIZATIONS:
            raise RaypathError(f"{option} {spec!r}: polarisation must be one of "
                               f"{', '.join(POLARIZATIONS)}")
        return Antenna(pattern, pol)
    try:
        return antenna_from_spec(spec, base_dir)
    except RaypathError as exc:
        raise RaypathError(f"{option} {spec!r}: {exc}") from None
