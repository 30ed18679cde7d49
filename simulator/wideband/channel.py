"""Wideband channels: CFR at many frequencies from one geometric pass, CIR, path list, taps.

The geometric stage (:meth:`raypath.simulator.paths.solver.PathSolver.trace`) runs once; this
module evaluates the physical stage (:func:`raypath.simulator.paths.field.path_response`)
at K frequencies, in chunks of frequencies so that memory stays bounded for
K up to :data:`MAX_FREQUENCIES`, with the frequency-dependent ITU materials,
layer stacks, diffraction coefficients (when the geometry holds diffracted
paths) and antenna patterns evaluated at every frequency, and sums the paths of
each receiver.

Conventions
-----------
- Frequencies [Hz], delays and times [s], coefficients [1] (Sionna RT's ``a``:
  LOS with isotropic V antennas ``a = lambda / (4 pi d)``, real).
- Time-harmonic factor exp(+j 2 pi f t); the channel frequency response of
  receiver r is ``H_r(f) = sum_{i in r} a_i(f) exp(-j 2 pi f tau_i)`` with
  ``tau_i = L_i / c`` (unfolded length over the speed of light).
- Frequency-flat approximation (``frequency_flat=True``): every ``a_i`` is
  taken at the centre frequency ``f_c`` (default the middle of the band, as
  Sionna RT's ``Paths.cfr`` takes them at ``scene.frequency``); only the delay
  phase varies with f. At ``f = f_c`` both agree exactly.
- Impulse responses are complex baseband envelopes (:func:`raypath.physics.signals.impulse_response`):
  ``r(t_n) = sum_k w_k S(f_k) H(f_k) exp(+j 2 pi (f_k - f_0) t_n) / sum_k w_k`` on
  ``t_n = n / (N df)``, ``N = oversampling K``, with ``f_0`` the first frequency,
  ``w`` the spectral window and ``S`` the pulse spectrum (1 without a pulse).
  A path at delay tau peaks at ``t = tau`` with ``|r| ~ |a| <S w> / <w>``; the time
  axis is unambiguous over ``[0, 1 / df)``.
- Discrete path list: ``h(t) = sum_i a_i(f_c) delta(t - tau_i)``; band-limited
  taps ``h_l = sum_i a_i(f_c) exp(-j 2 pi f_c tau_i) sinc(l - W tau_i)``
  (:func:`raypath.physics.signals.time_channel_taps`, Sionna's ``Paths.taps``).

Memory: the physical stage peaks at about 700 bytes per (path, frequency) pair
(measured, validation/wideband_speed.py); a chunk holds at most
``max_chunk_elements`` pairs (default :data:`CHUNK_ELEMENTS` = 2^16, about 50 MB;
larger chunks are no faster), and the result is ``16 n_rx K`` bytes.
Chunking changes nothing in the result (each frequency is evaluated on its own).

References
----------
.. [1] Sionna RT 2.2.0, ``Paths.cfr``, ``Paths.cir``, ``Paths.taps``.
.. [2] D. Tse, P. Viswanath, Fundamentals of Wireless Communication, 2005, eq. 2.34.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from raypath.physics import signals
from raypath.physics.materials import SPEED_OF_LIGHT
from raypath.simulator.errors import RaypathError
from raypath.simulator.io import wideband_io
from raypath.simulator.io.files import json_bytes, json_compatible, write_atomic
from raypath.simulator.paths.accuracy import material_validity, summary, truncation_ratio
from raypath.simulator.paths.field import (PathKinematics, SurfaceModel, check_frequencies,
                                           path_response)
from raypath.simulator.paths.geometry import PathGeometry
from raypath.simulator.scene.devices import Receivers, Transmitter

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]
IntArray = npt.NDArray[np.int64]
Pulse = Literal["none", "gaussian", "monocycle", "raised_cosine"]
PULSES = ("none", "gaussian", "monocycle", "raised_cosine")

MAX_FREQUENCIES = 1_000_000
"""Most frequencies per call (the CFR alone is 16 n_rx K bytes)."""
CHUNK_ELEMENTS = 1 << 16
"""Default most (path, frequency) pairs per chunk of the physical stage (~50 MB peak)."""


@dataclass(frozen=True, eq=False)
class WidebandChannel:
    """Channel of every receiver at K frequencies, with the paths it sums.

    Attributes
    ----------
    frequency_hz : (K,) float64
        Frequencies [Hz].
    H : (n_rx, K) complex128
        Channel frequency response [1] of each receiver.
    center_frequency_hz : float
        Frequency [Hz] of the path coefficients ``a`` (and of all of them when
        ``frequency_flat``).
    rx : (P,) int64, delay_s : (P,) float64, a : (P,) complex128
        The discrete path list: receiver, delay [s], coefficient at the centre frequency [1].
    frequency_flat : bool
        Whether ``H`` uses the centre-frequency coefficients at every frequency.
    transmitters : (1, 3) float64
        Transmitter position [m].
    receivers : (n_rx, 3) float64
        Receiver positions [m]; ``num_receivers`` is their count.
    warnings : list of str
        Material warnings (validity ranges, layer stacks) of the physical stage.
    """

    frequency_hz: FloatArray
    H: ComplexArray
    center_frequency_hz: float
    rx: IntArray
    delay_s: FloatArray
    a: ComplexArray
    frequency_flat: bool
    transmitters: FloatArray
    receivers: FloatArray
    warnings: list[str] = field(default_factory=list)
    metadata: dict = field(default_factory=dict)
    """The plan (``plan``: the trace's, with the wideband stage), the stage times
    (``timings_s``) and the error estimates (``errors``: order truncation per receiver
    at the centre frequency, materials outside their validity ranges)."""

    @property
    def num_receivers(self) -> int:
        return len(self.receivers)

    def per_receiver(self) -> tuple[ComplexArray, FloatArray, npt.NDArray[np.bool_]]:
        """Path list padded per receiver: ``a`` and ``tau`` (n_rx, P_max), and the valid mask."""
        counts = np.bincount(self.rx, minlength=self.num_receivers)
        width = int(counts.max()) if counts.size else 0
        a = np.zeros((self.num_receivers, width), np.complex128)
        tau = np.zeros((self.num_receivers, width))
        mask = np.zeros((self.num_receivers, width), bool)
        order = np.argsort(self.rx, kind="stable")
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        slot = np.arange(len(order)) - np.repeat(starts, counts)
        r = self.rx[order]
        a[r, slot], tau[r, slot], mask[r, slot] = self.a[order], self.delay_s[order], True
        return a, tau, mask

    def to_dict(self) -> dict:
        """Strict-JSON data: frequencies [Hz], ``H`` as ``{"re", "im"}`` (n_rx, K), the
        path list (receiver, delay [s], ``a`` as re/im at the centre frequency), devices."""
        return json_compatible({
            "frequency_hz": self.frequency_hz, "center_frequency_hz": self.center_frequency_hz,
            "H": {"re": self.H.real, "im": self.H.imag}, "frequency_flat": self.frequency_flat,
            "transmitters": self.transmitters, "receivers": self.receivers,
            "paths": {"rx": self.rx, "delay_s": self.delay_s,
                      "a": {"re": self.a.real, "im": self.a.imag}},
            "warnings": list(self.warnings)})

    def save(self, path: str | Path) -> Path:
        """Write ``.npz`` (every array, :func:`raypath.simulator.io.wideband_io.channel_npz_bytes`)
        or ``.json`` (:meth:`to_dict`); returns the path."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".npz":
            write_atomic(path, wideband_io.channel_npz_bytes(self))
        elif suffix == ".json":
            write_atomic(path, json_bytes(self.to_dict()))
        else:
            raise RaypathError(f"unknown channel format {suffix or 'without suffix'!r} for "
                               f"{path}: use .npz or .json")
        return path


def check_band(frequency_hz: npt.ArrayLike) -> FloatArray:
    """Frequencies as a (K,) float64 array [Hz], 1 <= K <= :data:`MAX_FREQUENCIES`, or an error."""
    f = check_frequencies(frequency_hz)
    if len(f) > MAX_FREQUENCIES:
        raise RaypathError(f"at most {MAX_FREQUENCIES:,} frequencies per call, got {len(f):,}")
    return f


def channel(scene, geometry: PathGeometry, frequency_hz: npt.ArrayLike, *,
            transmitter: Transmitter | None = None, receivers: Receivers | None = None,
            surface_model: SurfaceModel = "sionna_slab", frequency_flat: bool = False,
            center_frequency_hz: float | None = None, chunk_frequencies: int | None = None,
            max_chunk_elements: int = CHUNK_ELEMENTS, diffraction_model: str | None = None
            ) -> WidebandChannel:
    """Channel frequency responses H (n_rx, K) of traced paths at K frequencies [Hz].

    Parameters
    ----------
    scene : Scene
        The scene the geometry was traced in (materials, faces, wedges).
    geometry : PathGeometry
        Result of :meth:`raypath.simulator.paths.solver.PathSolver.trace` (frequency-free).
    frequency_hz : (K,) float
        Frequencies [Hz], any order and spacing (uniform for an impulse response).
    transmitter, receivers : optional
        Orientations and antennas (defaults: isotropic V, unrotated).
    surface_model : {"sionna_slab", "multilayer"}
        Surface coefficients (see :mod:`raypath.simulator.paths.field`).
    frequency_flat : bool
        Coefficients at the centre frequency only; the delay phase varies with f.
    center_frequency_hz : float, optional
        Centre frequency [Hz] of the path list and of the frequency-flat
        coefficients; default ``(min(f) + max(f)) / 2``.
    chunk_frequencies : int, optional
        Frequencies per chunk of the physical stage; default
        ``max(1, max_chunk_elements // P)``.
    max_chunk_elements : int
        Bound on (path, frequency) pairs per chunk when ``chunk_frequencies`` is not given.
    diffraction_model : str, optional
        Passed to :func:`raypath.simulator.paths.field.path_response` (diffracted paths).

    Returns
    -------
    WidebandChannel
    """
    f = check_band(frequency_hz)
    fc = 0.5 * (f.min() + f.max()) if center_frequency_hz is None else center_frequency_hz
    fc = float(check_frequencies([fc])[0])
    if chunk_frequencies is not None and (int(chunk_frequencies) != chunk_frequencies
                                          or chunk_frequencies < 1):
        raise RaypathError(f"chunk_frequencies must be an integer >= 1, got {chunk_frequencies!r}")
    if int(max_chunk_elements) < 1:
        raise RaypathError(f"max_chunk_elements must be >= 1, got {max_chunk_elements!r}")
    g = geometry
    n_rx = len(g.receivers)
    p = g.num_paths
    kin = PathKinematics.of(g)
    tau = kin.length / SPEED_OF_LIGHT
    extra = {} if diffraction_model is None else {"diffraction_model": diffraction_model}

    def response(freqs):
        return path_response(scene, g, freqs, transmitter, receivers, surface_model,
                             kinematics=kin, **extra)

    H = np.zeros((n_rx, len(f)), np.complex128)
    t0 = time.perf_counter()
    if p == 0:
        return WidebandChannel(f, H, fc, g.rx.copy(), tau, np.zeros(0, np.complex128),
                               bool(frequency_flat), g.transmitters, g.receivers, [],
                               _metadata(scene, g, f, np.zeros(0), time.perf_counter() - t0))
    centre = response([fc])
    a_c = centre.a[:, 0]
    warnings = set(centre.warnings)
    order = np.argsort(g.rx, kind="stable")          # group the paths of each receiver
    rx_sorted = g.rx[order]
    starts = np.flatnonzero(np.r_[True, rx_sorted[1:] != rx_sorted[:-1]])
    owners = rx_sorted[starts]
    step = int(chunk_frequencies) if chunk_frequencies is not None else max(
        1, int(max_chunk_elements) // p)
    for s in range(0, len(f), step):
        fk = f[s:s + step]
        if frequency_flat:
            a = a_c[:, None]
        else:
            resp = response(fk)
            a = resp.a
            warnings.update(resp.warnings)
        terms = a[order] * np.exp(-2j * np.pi * tau[order][:, None] * fk[None, :])
        H[owners, s:s + step] = np.add.reduceat(terms, starts, axis=0)
    return WidebandChannel(f, H, fc, g.rx.copy(), tau, a_c, bool(frequency_flat),
                           g.transmitters, g.receivers, sorted(warnings),
                           _metadata(scene, g, f, np.abs(a_c) ** 2, time.perf_counter() - t0))


def _metadata(scene, g: PathGeometry, f: FloatArray, power: FloatArray, seconds: float) -> dict:
    """Plan, stage times and errors of a channel (see :class:`WidebandChannel`)."""
    plan = dict(g.stats.get("plan") or {})
    if plan:
        used = [u for u in plan["used"] if u != "wideband_stage"]
        skipped = dict(plan["skipped"])
        if len(f) > 1:
            used.append("wideband_stage")
            skipped.pop("wideband_stage", None)
        plan.update(kind="radar" if plan.get("kind") == "radar" else "wideband", used=used,
                    skipped=skipped)
    timings = {**g.stats.get("timings_s", {}), "physical": round(seconds, 6)}
    depth = int(g.num_interactions.max(initial=0)) if g.num_paths else 0
    last = int(g.stats.get("max_depth", depth))
    trunc = truncation_ratio(power, g.num_interactions, g.rx, len(g.receivers), last) \
        if last > 0 else np.zeros(len(g.receivers))
    errors = {"truncation": {"per_receiver": trunc.tolist(), **summary(trunc),
                             "last_order": last,
                             "meaning": "power of the last order over the total, at the "
                                        "centre frequency"},
              "materials_outside_validity": material_validity(scene, f)}
    return {"plan": plan, "timings_s": timings, "errors": errors}


def pulse_spectrum(pulse: Pulse, frequency_hz: npt.ArrayLike, rolloff: float = 0.25
                   ) -> FloatArray | ComplexArray:
    """Spectrum S(f) [1] of a pulse fitted to the band of ``frequency_hz`` [Hz].

    - ``"none"``: ``S = 1`` (the impulse response of the band-limited channel).
    - ``"gaussian"``: Gaussian-modulated carrier at the band centre, -3 dB full
      width of half the band (so -12 dB at the band edges),
      :func:`raypath.physics.signals.gaussian_pulse_spectrum`.
    - ``"monocycle"``: Gaussian monocycle peaking at the band centre.
    - ``"raised_cosine"``: raised cosine filling the band, ``B (1 + rolloff)`` = band width.
    """
    f = np.asarray(frequency_hz, dtype=np.float64)
    lo, hi = float(f.min()), float(f.max())
    centre, width = 0.5 * (lo + hi), hi - lo
    if pulse == "none":
        return np.ones(f.shape)
    if width <= 0:
        raise RaypathError("a pulse needs a band of at least two distinct frequencies")
    if pulse == "gaussian":
        return signals.gaussian_pulse_spectrum(f, centre, 0.5 * width)
    if pulse == "monocycle":
        return signals.gaussian_monocycle_spectrum(f, centre)
    if pulse == "raised_cosine":
        return signals.raised_cosine_spectrum(f, centre, width / (1.0 + rolloff), rolloff)
    raise RaypathError(f"unknown pulse {pulse!r}; use one of {', '.join(PULSES)}")


def impulse_response(ch: WidebandChannel, pulse: Pulse | npt.ArrayLike = "none", *,
                     window_name: signals.Window = "hann", oversampling: int = 1
                     ) -> tuple[FloatArray, ComplexArray]:
    """Baseband impulse response r(t) (n_rx, N) of ``S(f) H(f)`` on ``t_s`` (N,) [s].

    ``pulse`` is a name of :data:`PULSES` or the samples S(f_k) (K,) of a user
    spectrum (e.g. :func:`raypath.physics.signals.sampled_spectrum`). The frequencies must be
    uniformly spaced and increasing. See the module docstring for the time axis
    and the normalisation.
    """
    f = ch.frequency_hz
    if len(f) < 2:
        raise RaypathError("an impulse response needs at least 2 frequencies")
    s = pulse_spectrum(pulse, f) if isinstance(pulse, str) else np.asarray(pulse, np.complex128)
    if np.shape(s) != f.shape or not np.all(np.isfinite(s)):
        raise RaypathError(f"pulse spectrum must be {len(f)} finite samples")
    try:
        return signals.impulse_response(ch.H * s, f, window_name=window_name,
                                        oversampling=oversampling)
    except ValueError as exc:
        raise RaypathError(str(exc)) from None


def taps(ch: WidebandChannel, sampling_frequency_hz: float, l_min: int = -6, l_max: int = 50,
         normalize_delays: bool = False) -> tuple[IntArray, ComplexArray]:
    """Band-limited discrete-time taps (n_rx, L) at the centre frequency (Sionna's ``taps``)."""
    a, tau, mask = ch.per_receiver()
    try:
        return signals.time_channel_taps(a, tau, sampling_frequency_hz, ch.center_frequency_hz,
                                         l_min, l_max, normalize_delays, mask)
    except ValueError as exc:
        raise RaypathError(str(exc)) from None
