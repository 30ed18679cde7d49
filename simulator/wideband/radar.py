"""Ultra-wideband (through-wall) radar: a radar moved along a track, B-scans, background subtraction.

A monostatic radar (transmitter and receiver at the same point) or a
quasi-monostatic one (separated by ``baseline_m`` along the track, centred on
each position) with one antenna pattern (typically a table, :class:`raypath.physics.antennas.TablePattern`)
pointing along ``boresight``, is moved along a straight track in steps. At each
position the path solver traces the paths from the transmitter back to the
receiver (geometric stage, once per position), :func:`raypath.simulator.wideband.channel.channel`
evaluates them at every frequency of the band (physical stage, frequency-dependent
materials and layer stacks), and :func:`raypath.simulator.wideband.channel.impulse_response`
turns ``S(f) H(f)`` into the baseband response r(t) for the transmitted pulse
``S``. The B-scan is |r| in dB over (position, delay).

Conventions
-----------
- Positions [m], frequencies [Hz], delays [s] (two-way: the round-trip delay of
  an echo at range R is 2 R / c), amplitudes ``20 log10 |r|`` [dB] of the
  amplitude-preserving baseband response (:mod:`raypath.simulator.wideband.channel`).
- The antenna's local +x axis (the boresight of the registered ``tr38901``
  pattern and of the shipped table) is turned to ``boresight`` by the
  orientation ``(alpha, beta, 0)``, ``alpha = atan2(b_y, b_x)``, ``beta = -asin(b_z)``.
- A wall is one face carrying a layer stack (:mod:`raypath.physics.multilayer`); the
  transmitted ray is not deflected and the wall adds no path length, so the
  excess delay inside the wall (``(n - 1) d / c`` per crossing at normal
  incidence) is in the phase of the transmission coefficient and shows in r(t).
- Multiple echoes between a target and the wall (ghosts) are paths such as
  ``T R R R T`` (through the wall, target, back of the wall, target, through the
  wall): the default orders (3 reflections, 2 transmissions, depth 5) include the first.

Background subtraction (:func:`subtract`) takes the difference of the complex
responses of two acquisitions with the same track and band (e.g. a target moved
by a few centimetres, :func:`moved_scene`): everything static cancels exactly.

Notes
-----
Specular paths only (plus diffraction when the solver is configured for it): a
cylinder meshed as a prism returns an echo to a monostatic radar only from
facets whose normal points at the radar, so a curved target shows as a dotted
hyperbola whose density follows the number of facets.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
import numpy.typing as npt

from raypath.physics.antennas import Antenna
from raypath.simulator.errors import RaypathError
from raypath.simulator.io import wideband_io
from raypath.simulator.io.files import json_bytes, json_compatible, write_atomic
from raypath.simulator.paths.accuracy import summary
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.plan import Stages
from raypath.simulator.scene.devices import Receivers, Transmitter
from raypath.simulator.wideband import channel as wideband

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

MAX_POSITIONS = 100_000
"""Most radar positions per acquisition."""


def boresight_orientation(boresight: npt.ArrayLike) -> tuple[float, float, float]:
    """Orientation (alpha, beta, gamma) [rad] turning the antenna's +x axis to ``boresight``."""
    b = np.asarray(boresight, dtype=np.float64).reshape(-1)
    n = np.linalg.norm(b) if b.shape == (3,) else 0.0
    if not (np.isfinite(n) and n > 0):
        raise RaypathError(f"boresight must be a non-zero direction [x, y, z], got {boresight!r}")
    b = b / n
    return float(np.arctan2(b[1], b[0])), float(-np.arcsin(np.clip(b[2], -1.0, 1.0))), 0.0


def track_positions(start: npt.ArrayLike, end: npt.ArrayLike, step_m: float) -> FloatArray:
    """Positions (N, 3) [m] from ``start`` towards ``end`` every ``step_m`` (end included
    when the length is a whole number of steps, to 1e-9)."""
    a, b = np.asarray(start, float).reshape(-1), np.asarray(end, float).reshape(-1)
    if a.shape != (3,) or b.shape != (3,) or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise RaypathError("track ends must be finite points [x, y, z]")
    if not (np.isfinite(step_m) and step_m > 0):
        raise RaypathError(f"track step must be a positive length in metres, got {step_m!r}")
    length = float(np.linalg.norm(b - a))
    if length == 0:
        return a[None, :].copy()
    n = int(np.floor(length / step_m * (1 + 1e-9))) + 1
    if n > MAX_POSITIONS:
        raise RaypathError(f"track of {length:g} m at {step_m:g} m steps has {n:,} positions; "
                           f"at most {MAX_POSITIONS:,}")
    return a + np.arange(n)[:, None] * step_m * (b - a) / length


@dataclass(frozen=True)
class Radar:
    """A (quasi-)monostatic radar and its acquisition settings.

    Attributes
    ----------
    frequency_hz : (K,) float64
        Uniform frequency grid of the band [Hz].
    antenna : Antenna
        Pattern of both the transmitting and the receiving antenna.
    boresight : (3,) direction the antennas point to.
    baseline_m : float
        Transmitter-receiver separation along the track [m] (0: monostatic).
    pulse : str or (K,) array
        Pulse spectrum (:func:`raypath.simulator.wideband.channel.pulse_spectrum` name or samples).
    window_name, oversampling
        Of the inverse FFT (:func:`raypath.physics.signals.impulse_response`).
    solver : PathSolver
        Geometric stage (default: 3 reflections, 2 transmissions, depth 5, graph pruning,
        exact multilayer walls).
    """

    frequency_hz: FloatArray
    antenna: Antenna = field(default_factory=Antenna)
    boresight: tuple[float, float, float] = (0.0, 1.0, 0.0)
    baseline_m: float = 0.0
    pulse: str | ComplexArray = "gaussian"
    window_name: str = "hann"
    oversampling: int = 1
    solver: PathSolver = field(default_factory=lambda: PathSolver(
        3, 2, max_depth=5, pruning="graph", surface_model="multilayer"))

    def __post_init__(self) -> None:
        f = wideband.check_band(self.frequency_hz)
        if len(f) < 2:
            raise RaypathError("a radar band needs at least 2 frequencies")
        object.__setattr__(self, "frequency_hz", f)
        if not (np.isfinite(self.baseline_m) and self.baseline_m >= 0):
            raise RaypathError(f"baseline must be >= 0 m, got {self.baseline_m!r}")
        boresight_orientation(self.boresight)

    def antennas(self, position: FloatArray, direction: FloatArray
                 ) -> tuple[FloatArray, FloatArray]:
        """Transmitter and receiver positions (3,) [m] for a radar centred at ``position``."""
        half = 0.5 * self.baseline_m * direction
        return position - half, position + half


@dataclass(frozen=True, eq=False)
class BScan:
    """Responses of a radar along a track.

    Attributes
    ----------
    positions : (N, 3) float64
        Radar centre at each step [m]; ``track_m`` (N,) the distance along the track [m].
    t_s : (T,) float64
        Two-way delay axis [s].
    r : (N, T) complex128
        Baseband response at each position [1].
    frequency_hz : (K,), H : (N, K) complex128
        The channel frequency responses the responses come from.
    num_paths : (N,) int64
    metadata : dict
    """

    positions: FloatArray
    track_m: FloatArray
    t_s: FloatArray
    r: ComplexArray
    frequency_hz: FloatArray
    H: ComplexArray
    num_paths: npt.NDArray[np.int64]
    metadata: dict

    def amplitude_db(self) -> FloatArray:
        """``20 log10 |r|`` (N, T) [dB]; exactly zero responses give -inf."""
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(np.abs(self.r))

    def to_dict(self) -> dict:
        """Strict-JSON data: positions [m], delays [s], ``r`` and ``H`` as ``{"re", "im"}``."""
        return json_compatible({
            "positions": self.positions, "track_m": self.track_m, "t_s": self.t_s,
            "r": {"re": self.r.real, "im": self.r.imag}, "frequency_hz": self.frequency_hz,
            "H": {"re": self.H.real, "im": self.H.imag}, "num_paths": self.num_paths,
            "metadata": self.metadata})

    def save(self, path: str | Path, title: str = "B-scan") -> Path:
        """Write ``.npz`` (every array), ``.png`` (|r| [dB] over position and delay),
        ``.json`` (:meth:`to_dict`) or, for a path without one of these suffixes, a folder
        with bscan.npz and bscan.png (as ``raypath radar --out``). Returns the path."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".npz":
            write_atomic(path, wideband_io.bscan_npz_bytes(self))
        elif suffix == ".png":
            write_atomic(path, wideband_io.bscan_png_bytes(self, title))
        elif suffix == ".json":
            write_atomic(path, json_bytes(self.to_dict()))
        else:
            path.mkdir(parents=True, exist_ok=True)
            wideband_io.write_bscan(self, path, "bscan", title)
        return path


def acquire(scene, radar: Radar, positions: npt.ArrayLike,
            progress: Callable[[str, float], None] | None = None) -> BScan:
    """B-scan of ``radar`` at ``positions`` (N, 3) [m] in ``scene``.

    One geometric pass per position (transmitter and receiver move), the physical
    stage over the whole band per position.
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or not len(pos) or not np.all(np.isfinite(pos)):
        raise RaypathError(f"radar positions must be finite (N, 3) points, got shape {pos.shape}")
    if len(pos) > MAX_POSITIONS:
        raise RaypathError(f"at most {MAX_POSITIONS:,} radar positions, got {len(pos):,}")
    direction = pos[-1] - pos[0]
    norm = np.linalg.norm(direction)
    if norm > 0:
        direction = direction / norm
    elif radar.baseline_m > 0:
        raise RaypathError("a quasi-monostatic radar needs a track of at least two distinct "
                           "positions (the baseline lies along it)")
    orientation = boresight_orientation(radar.boresight)
    f = radar.frequency_hz
    diffraction_model = (getattr(radar.solver, "diffraction_model", None)
                         if getattr(radar.solver, "max_num_diffractions", 0) else None)
    rs, hs, counts, warnings = [], [], [], set()
    stages, truncation = Stages(), []
    with stages("plan"):
        plan = radar.solver.plan(scene, 1, n_frequencies=len(f), kind="radar")
    t = None
    for k, p in enumerate(pos):
        tx, rx = radar.antennas(p, direction)
        geometry = radar.solver.trace(scene, tx, rx[None, :], plan=plan)
        ch = wideband.channel(scene, geometry, f,
                              transmitter=Transmitter(tuple(tx), orientation, radar.antenna),
                              receivers=Receivers(rx[None, :], orientation, radar.antenna),
                              surface_model=radar.solver.surface_model,
                              diffraction_model=diffraction_model)
        t, r = wideband.impulse_response(ch, radar.pulse, window_name=radar.window_name,
                                         oversampling=radar.oversampling)
        for name, seconds in ch.metadata["timings_s"].items():
            stages.add(name, seconds)
        truncation.append(ch.metadata["errors"]["truncation"]["max"])
        rs.append(r[0])
        hs.append(ch.H[0])
        counts.append(geometry.num_paths)
        warnings.update(ch.warnings)
        if progress is not None:
            progress("positions", (k + 1) / len(pos))
    track = np.linalg.norm(pos - pos[0], axis=1)
    meta = {"scene": scene.name, "scene_hash": scene.content_hash,
            "solver": radar.solver.settings(), "pruning_used": geometry.stats.get("pruning"),
            "baseline_m": radar.baseline_m,
            "boresight": list(radar.boresight), "antenna": radar.antenna.describe(),
            "pulse": radar.pulse if isinstance(radar.pulse, str) else "samples",
            "window": radar.window_name, "oversampling": radar.oversampling,
            "band_hz": [float(f[0]), float(f[-1])], "points": len(f),
            "warnings": sorted(warnings),
            "plan": ch.metadata["plan"], "timings_s": stages.as_dict(),
            "errors": {"truncation": {"per_position": truncation, **summary(truncation),
                                      "meaning": "power of the last order over the total "
                                                 "(centre frequency), per position"},
                       "materials_outside_validity": ch.metadata["errors"][
                           "materials_outside_validity"]}}
    return BScan(pos, track, t, np.array(rs), f, np.array(hs), np.array(counts, np.int64), meta)


def subtract(scan: BScan, background: BScan) -> BScan:
    """Background subtraction: ``scan.r - background.r`` (same track, band and time axis)."""
    if (scan.positions.shape != background.positions.shape
            or not np.allclose(scan.positions, background.positions, rtol=0, atol=1e-9)):
        raise RaypathError("background subtraction needs the same radar positions")
    if scan.t_s.shape != background.t_s.shape or not np.array_equal(scan.frequency_hz,
                                                                     background.frequency_hz):
        raise RaypathError("background subtraction needs the same band and time axis")
    meta = dict(scan.metadata)
    meta["background_subtracted"] = {"background_scene_hash": background.metadata.get("scene_hash")}
    return replace(scan, r=scan.r - background.r, H=scan.H - background.H,
                   num_paths=scan.num_paths + background.num_paths, metadata=meta)


def moved_scene(scene, object_name: str, offset_m: npt.ArrayLike):
    """A copy of ``scene`` with the object ``object_name`` translated by ``offset_m`` (3,) [m].

    The scene is rebuilt from its cleaned triangles (same materials and names);
    closed objects whose normals point inward (rooms) stay inward.
    """
    from raypath.simulator.scene.model import MeshObject, build_scene

    d = np.asarray(offset_m, dtype=np.float64).reshape(-1)
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise RaypathError(f"offset must be finite [dx, dy, dz] in metres, got {offset_m!r}")
    if object_name not in scene.object_names:
        raise RaypathError(f"no object {object_name!r} in scene {scene.name!r}; objects: "
                           f"{', '.join(scene.object_names)}")
    objects = []
    for k, name in enumerate(scene.object_names):
        tris = np.flatnonzero(scene.triangle_object == k)
        if not len(tris):
            continue
        used, local = np.unique(scene.triangles[tris], return_inverse=True)
        v = scene.vertices[used] + (d if name == object_name else 0.0)
        t = local.reshape(-1, 3)
        corners = v[t]
        volume = np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2])).sum()
        inward = bool(np.all(scene.triangle_closed[tris]) and volume < 0)
        objects.append(MeshObject(name=name, vertices=v, triangles=t,
                                  material=scene.materials[int(scene.triangle_material[tris[0]])],
                                  reflectance=scene.object_reflectance[k], inward=inward))
    return build_scene(scene.name, objects, transmitters=scene.transmitters,
                       receivers=scene.receivers, extras=scene.extras)
