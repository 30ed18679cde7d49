"""The result of an optical run: per-order impulse responses h(t) with their standard errors.

``h`` is in 1/s per watt of source power (``sum(h) * dt`` is the DC gain). Also the
convolution of an impulse response with a transmitted pulse (:func:`convolve_pulse`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from raypath.simulator.io import optical_io
from raypath.simulator.io.files import json_bytes, json_compatible, write_atomic

from raypath.simulator.optical.setup import (OpticalError, TimeGrid)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class ImpulseResponse:
    """Per-bounce impulse responses of every (source, receiver) pair, with errors.

    Attributes
    ----------
    method : {"emitter", "receiver", "quadrature"}
    transmitter_names, receiver_names : tuple of str
        Names of the sources and the receivers; pair ``(i, j)`` is source i to receiver j.
    transmitters : (n_src, 3) float64
        Source positions [m].
    receivers : (n_rx, 3) float64
        Receiver positions [m] (a surface receiver's is the one it was given, unused).
    source_power_w : (n_src,) float64
        Emitted optical power of each source [W].
    grid : TimeGrid
    h : (n_src, n_rx, K + 1, n_bins) float64
        h(t) per order [1/s per W emitted]; order 0 is the exact LOS term.
    h_stderr : (n_src, n_rx, K + 1, n_bins) float64
        Monte-Carlo standard error of ``h`` per bin [1/s per W].
    h_total_stderr : (n_src, n_rx, n_bins) float64
        Standard error of the total ``h.sum(axis=2)`` per bin (orders correlated).
    power_w, power_stderr_w : (n_src, n_rx, K + 1) float64
        Received power per order and its standard error [W].
    total_stderr_w : (n_src, n_rx) float64
        Standard error of the total received power [W].
    delay_moments : (n_src, n_rx, K + 1, 2) float64
        Sum over contributions of ``power t`` [W s] and ``power t^2`` [W s^2], unbinned.
    power_outside_grid_w : (n_src, n_rx, K + 1) float64
        Power whose delay falls beyond the grid (in ``power_w``, not in ``h``).
    paths : int
        Paths traced per source (emitter) or per receiver (receiver method).
    segments : int
        Ray segments cast (continuation rays plus shadow rays).
    shadow_segments : int
        Of which occlusion (next-event) segments.
    seconds : float
        Wall time [s].
    """

    method: str
    transmitter_names: tuple[str, ...]
    receiver_names: tuple[str, ...]
    transmitters: FloatArray
    receivers: FloatArray
    source_power_w: FloatArray
    grid: TimeGrid
    h: FloatArray
    h_stderr: FloatArray
    h_total_stderr: FloatArray
    power_w: FloatArray
    power_stderr_w: FloatArray
    total_stderr_w: FloatArray
    delay_moments: FloatArray
    power_outside_grid_w: FloatArray
    paths: int
    segments: int
    seconds: float
    shadow_segments: int = 0
    warnings: tuple[str, ...] = ()
    metadata: dict = field(default_factory=dict)
    """The run's plan and stage times (``plan``, ``timings_s``), when a solver made it."""

    def errors(self) -> dict:
        """The error estimates of this response, per (source, receiver) pair and overall.

        ``monte_carlo``: the relative standard error of each pair's total power (the
        per-order and per-bin errors are ``power_stderr_w`` and ``h_stderr``);
        ``truncation``: the power of the last order estimated (``bounces``) over the
        total, which the orders beyond the bounce budget carry about again (times
        rho / (1 - rho) for a mean reflectance rho); ``bins_relative_stderr``: the largest
        relative standard error of the total h(t) over the bins holding 90 % of the
        power (the bins a user reads).
        """
        total = self.power_w.sum(axis=2)
        rel = np.divide(self.total_stderr_w, total, out=np.zeros_like(total), where=total > 0)
        last = self.power_w[..., -1] if self.bounces > 0 else np.zeros_like(total)
        trunc = np.divide(last, total, out=np.zeros_like(total), where=total > 0)
        h, e = self.h_total, self.h_total_stderr
        bins = np.zeros(total.shape)
        for idx in np.ndindex(total.shape):
            order = np.argsort(h[idx])[::-1]
            cum = np.cumsum(h[idx][order])
            if not len(cum) or cum[-1] <= 0:
                continue
            top = order[:int(np.searchsorted(cum, 0.9 * cum[-1])) + 1]
            bins[idx] = float(np.max(e[idx][top] / h[idx][top]))

        def stats(a) -> dict:
            return {"per_pair": a.tolist(), "max": float(a.max(initial=0.0)),
                    "median": float(np.median(a)) if a.size else 0.0}

        return {"monte_carlo": {**stats(rel), "meaning": "standard error / total power",
                                "paths": self.paths},
                "truncation": {**stats(trunc), "last_order": self.bounces,
                               "meaning": "power of the last order over the total"},
                "bins_relative_stderr": {**stats(bins),
                                         "meaning": "largest stderr / h over the bins "
                                                    "holding 90 % of the power"}}

    @property
    def bounces(self) -> int:
        return self.h.shape[2] - 1

    @property
    def h_total(self) -> FloatArray:
        """Total h(t) [1/s per W], shape (n_src, n_rx, n_bins)."""
        return self.h.sum(axis=2)

    @property
    def dc_gain(self) -> FloatArray:
        """H(0) = received / emitted power per pair, all orders, shape (n_src, n_rx)."""
        return self.power_w.sum(axis=2) / self.source_power_w[:, None]

    @property
    def mean_delay_s(self) -> FloatArray:
        """Power-weighted mean delay [s] over all orders, (n_src, n_rx); NaN-free (0 if no power)."""
        p = self.power_w.sum(axis=2)
        m1 = self.delay_moments[..., 0].sum(axis=2)
        return np.divide(m1, p, out=np.zeros_like(p), where=p > 0)

    @property
    def rms_delay_spread_s(self) -> FloatArray:
        """RMS delay spread [s] over all orders (Barry eq. 13 of the moments), (n_src, n_rx)."""
        p = self.power_w.sum(axis=2)
        m2 = self.delay_moments[..., 1].sum(axis=2)
        mu = self.mean_delay_s
        var = np.divide(m2, p, out=np.zeros_like(p), where=p > 0) - mu * mu
        return np.sqrt(np.maximum(var, 0.0))

    def pair(self, source: int | str = 0, receiver: int | str = 0) -> tuple[int, int]:
        """Indices ``(i, j)`` of a (source, receiver) pair given by index or name."""
        i = (self.transmitter_names.index(source) if isinstance(source, str)
             else int(source))
        j = (self.receiver_names.index(receiver) if isinstance(receiver, str)
             else int(receiver))
        return i, j

    def to_dict(self) -> dict:
        """Strict-JSON data: devices, time grid, per-order ``h`` [1/s per W] and its
        standard error, powers [W] and errors, and the per-pair summary of summary.json
        (DC gain, mean delay and RMS delay spread)."""
        return json_compatible({
            "method": self.method, "transmitter_names": list(self.transmitter_names),
            "receiver_names": list(self.receiver_names), "transmitters": self.transmitters,
            "receivers": self.receivers, "source_power_w": self.source_power_w,
            "bin_width_s": self.grid.bin_width_s, "n_bins": self.grid.n_bins,
            "h": self.h, "h_stderr": self.h_stderr, "h_total_stderr": self.h_total_stderr,
            "power_w": self.power_w, "power_stderr_w": self.power_stderr_w,
            "total_stderr_w": self.total_stderr_w,
            "power_outside_grid_w": self.power_outside_grid_w,
            "summary": optical_io.summary(self)})

    def save(self, path: str | Path) -> Path:
        """Write by suffix: ``.npz`` (h.npz), ``.csv`` (h.csv), ``.png`` (the plot), ``.json``
        (:meth:`to_dict`), or, for a path without one of these suffixes, a folder with
        h.csv, h.npz, summary.json and h.png (as ``raypath ir --out``). Returns the path."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".npz":
            write_atomic(path, optical_io.h_npz_bytes(self))
        elif suffix == ".csv":
            write_atomic(path, optical_io.h_csv_text(self).encode())
        elif suffix == ".png":
            write_atomic(path, optical_io.plot_png_bytes(self))
        elif suffix == ".json":
            write_atomic(path, json_bytes(self.to_dict()))
        else:
            path.mkdir(parents=True, exist_ok=True)
            optical_io.write_ir(self, path)
        return path


# --------------------------------------------------------------------------- pulses
def convolve_pulse(h: FloatArray, bin_width_s: float, pulse_w: FloatArray,
                   pulse_dt_s: float | None = None) -> FloatArray:
    """Received optical power [W] for a transmitted power waveform ``pulse_w`` [W].

    ``y(t) = (h * x)(t)``, discretised on the grid of ``h`` (``y[n] = sum_k h[k]
    x[n - k] dt``). A pulse sampled with another step ``pulse_dt_s`` is linearly
    interpolated onto the grid first. Output length ``len(h) + len(x) - 1``.

    Parameters
    ----------
    h : (n_bins,) float64
        Impulse response [1/s] (per watt).
    pulse_w : (m,) float64
        Transmitted power samples [W], starting at t = 0.
    """
    x = np.asarray(pulse_w, dtype=np.float64)
    if x.ndim != 1 or not len(x) or not np.all(np.isfinite(x)):
        raise OpticalError("the pulse must be a non-empty 1-D array of finite samples")
    if pulse_dt_s is not None and pulse_dt_s != bin_width_s:
        if not (math.isfinite(pulse_dt_s) and pulse_dt_s > 0):
            raise OpticalError(f"pulse sample step must be positive, got {pulse_dt_s}")
        t_end = (len(x) - 1) * pulse_dt_s
        grid_t = np.arange(int(math.floor(t_end / bin_width_s + 1e-9)) + 1) * bin_width_s
        x = np.interp(grid_t, np.arange(len(x)) * pulse_dt_s, x)
    from scipy.signal import fftconvolve

    return fftconvolve(np.asarray(h, dtype=np.float64), x) * bin_width_s
