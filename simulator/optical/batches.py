"""Monte-Carlo runs in batches: a response rebuilt from its ``h.npz``, and independent
runs of one setup merged.

A run of N paths split into batches (``raypath ir --batch K/N``, batch tiles on several
workers, seeds ``SeedSequence([seed, K, N])``) gives one response per batch; merged here
they are one estimate of the whole run: identical for a given seed and number of
batches, and within the standard errors of the run traced in one piece.
"""

from __future__ import annotations

import io

import numpy as np
import numpy.typing as npt

from raypath.simulator.optical.response import ImpulseResponse
from raypath.simulator.optical.setup import TimeGrid

FloatArray = npt.NDArray[np.float64]


def read_response_npz(data: bytes) -> ImpulseResponse:
    """The response an ``h.npz`` holds (written by
    :func:`raypath.simulator.io.optical_io.h_npz_bytes`)."""
    with np.load(io.BytesIO(data)) as z:
        return ImpulseResponse(
            method=str(z["method"]), transmitter_names=tuple(z["sources"].tolist()),
            receiver_names=tuple(z["receivers"].tolist()), transmitters=z["source_positions"],
            receivers=z["receiver_positions"], source_power_w=z["source_power_w"],
            grid=TimeGrid(float(z["bin_width_s"]), len(z["t_s"])), h=z["h"],
            h_stderr=z["h_stderr"], h_total_stderr=z["h_total_stderr"], power_w=z["power_w"],
            power_stderr_w=z["power_stderr_w"], total_stderr_w=z["total_stderr_w"],
            delay_moments=z["delay_moments"], power_outside_grid_w=z["power_outside_grid_w"],
            paths=int(z["paths"]), segments=int(z["segments"]),
            seconds=float(z["seconds"]), shadow_segments=int(z["shadow_segments"]),
            warnings=tuple(z["warnings"].tolist()))


def merge_runs(parts: list[ImpulseResponse]) -> ImpulseResponse:
    """One response from independent runs of one setup (batches of a Monte-Carlo run
    split across workers): estimates weighted by their path counts, standard errors
    combined as those of independent means, counts and times summed. Order 0 (the exact
    LOS term) is the same in every run and is kept as it is."""
    first = parts[0]
    n = np.array([p.paths for p in parts], dtype=np.float64)
    w = n / n.sum()

    def mean(name: str) -> FloatArray:
        out = sum(wk * getattr(p, name) for wk, p in zip(w, parts))
        exact = getattr(first, name)
        if exact.ndim >= 3:
            out[:, :, 0] = exact[:, :, 0]
        return out

    def stderr(name: str) -> FloatArray:
        return np.sqrt(sum((wk * getattr(p, name)) ** 2 for wk, p in zip(w, parts)))

    warnings = tuple(dict.fromkeys(m for p in parts for m in p.warnings))
    return ImpulseResponse(
        method=first.method, transmitter_names=first.transmitter_names,
        receiver_names=first.receiver_names, transmitters=first.transmitters,
        receivers=first.receivers, source_power_w=first.source_power_w, grid=first.grid,
        h=mean("h"), h_stderr=stderr("h_stderr"), h_total_stderr=stderr("h_total_stderr"),
        power_w=mean("power_w"), power_stderr_w=stderr("power_stderr_w"),
        total_stderr_w=stderr("total_stderr_w"), delay_moments=mean("delay_moments"),
        power_outside_grid_w=mean("power_outside_grid_w"), paths=int(n.sum()),
        segments=sum(p.segments for p in parts), seconds=sum(p.seconds for p in parts),
        shadow_segments=sum(p.shadow_segments for p in parts), warnings=warnings)
