"""The optical solver: impulse responses of a scene's optical links, configured once.

``OpticalSolver(...)(scene, transmitters, receivers) -> ImpulseResponse``, the
calling convention of every raypath solver (the optical sources play the
transmitters). It resolves the devices and the scene's reflectances
(:func:`~raypath.simulator.optical.setup.prepare`), makes the time grid that holds
every delay (:func:`~raypath.simulator.optical.setup.make_grid`) and runs the
Monte-Carlo estimator of :mod:`raypath.simulator.optical.montecarlo`, from the
receivers or from the emitters; order 0 (line of sight) is exact.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Sequence

from raypath.physics.optics import LambertianSource, Receiver
from raypath.simulator.optical.montecarlo import impulse_response
from raypath.simulator.optical.response import ImpulseResponse
from raypath.simulator.plan import Stages, build_structures, plan_optical
from raypath.simulator.optical.setup import (Method, OpticalError, OpticalProgress, make_grid,
                                             parse_receiver, parse_source, prepare,
                                             scene_devices)

MAX_PATHS = 10**10
"""Most Monte-Carlo paths per source or receiver accepted in one call."""


@dataclass(frozen=True)
class OpticalSolver:
    """Configured Monte-Carlo impulse-response solver of indoor optical channels.

    Parameters
    ----------
    method : {"receiver", "emitter"}
        Trace from the receivers (path tracing with next-event estimation to the
        sources; default) or from the emitters (light tracing).
    paths : int
        Paths per receiver (receiver method) or per source (emitter method).
    bounces : int
        Bounce budget K: orders 0..K are estimated.
    bin_width_s : float
        Histogram bin width [s].
    t_max_s : float, optional
        End of the time grid [s]; default long enough for every path of K bounces.
    seed : int, optional
        Seed of the random generator (results are identical for one seed).
    russian_roulette : bool
        End paths by Russian roulette on the reflectance (else weights decay and every
        path runs K bounces).
    default_reflectance : float, optional
        Lambertian reflectance of objects that give none (else they are an error).
    budget_s : float, optional
        Refuse a run estimated to take longer [s] (default ``RAYPATH_BUDGET_S`` or one hour).
    """

    method: Method = "receiver"
    paths: int = 100_000
    bounces: int = 10
    bin_width_s: float = 0.2e-9
    t_max_s: float | None = None
    seed: int | None = None
    russian_roulette: bool = True
    default_reflectance: float | None = None
    budget_s: float | None = None

    def __post_init__(self) -> None:
        if self.method not in ("emitter", "receiver"):
            raise OpticalError(f"method must be 'emitter' or 'receiver', got {self.method!r}")
        if int(self.paths) != self.paths or not 1 <= self.paths <= MAX_PATHS:
            raise OpticalError(f"paths must be an integer in [1, {MAX_PATHS:.0e}], "
                               f"got {self.paths!r}")
        if int(self.bounces) != self.bounces or self.bounces < 0:
            raise OpticalError(f"bounces must be an integer >= 0, got {self.bounces!r}")

    def __call__(self, scene, transmitters: Sequence[LambertianSource | dict] | None = None,
                 receivers: Sequence[Receiver | dict] | None = None, *,
                 progress: OpticalProgress | None = None) -> ImpulseResponse:
        """The per-order impulse responses of every (source, receiver) pair.

        Parameters
        ----------
        scene : Scene
            A scene with reflectances (e.g. ``raypath.load_scene("barry1993_a")``).
        transmitters : sequence of LambertianSource or dict, optional
            The optical sources (dicts as in a scene file's ``optical.sources``);
            default the scene's own.
        receivers : sequence of Receiver or dict, optional
            The photodiodes (dicts as in ``optical.receivers``); default the scene's.
        progress : callable, optional
            ``progress(fraction done, relative standard error of the total power)``.
        """
        stages = Stages()
        with stages("plan"):
            plan = plan_optical(self.method, int(self.bounces))
        build_structures(scene, plan, stages)
        own_sources, own_receivers = scene_devices(scene)
        sources = own_sources if transmitters is None else [
            _device(d, k, parse_source) for k, d in enumerate(transmitters)]
        detectors = own_receivers if receivers is None else [
            _device(d, k, parse_receiver) for k, d in enumerate(receivers)]
        opt = prepare(scene, sources, detectors, default_reflectance=self.default_reflectance)
        grid = make_grid(scene, sources, detectors, self.bin_width_s, int(self.bounces),
                         self.t_max_s, n_pairs=opt.n_pairs)
        with stages("geometric_and_physical"):
            response = impulse_response(opt, self.method, int(self.paths), int(self.bounces),
                                        grid, seed=self.seed,
                                        russian_roulette=self.russian_roulette,
                                        progress=progress, budget_s=self.budget_s)
        return dataclasses.replace(response, metadata={"plan": plan.as_dict(),
                                                       "timings_s": stages.as_dict(),
                                                       "errors": response.errors()})


def _device(spec: Any, index: int, parse):
    """A device object as given, or parsed from its mapping."""
    if isinstance(spec, dict):
        return parse(spec, index)
    if isinstance(spec, (LambertianSource, Receiver)):
        return spec
    raise OpticalError(f"device {index}: expected a mapping or a device object, "
                       f"got {type(spec).__name__}")
