"""raypath: radio and optical-wireless propagation simulator.

The names a user needs, resolved on first use (``import raypath`` imports nothing
heavy: no numpy kernels, no Embree, no numba until a solver runs)::

    import raypath

    scene = raypath.load_scene("street_canyon")             # shipped name, file or sionna:NAME
    paths = raypath.PathSolver(max_num_reflections=2)(
        scene, [-60, 0, 8], [[40, 2, 1.5], [15, 25, 1.5]], frequency_hz=3.5e9)
    grid = raypath.plane_grid([-80, -30, 80, 30], height_m=1.5, cell_m=2.0)
    cmap = raypath.CoverageSolver(max_num_reflections=2)(
        scene, [[-60, 0, 8]], grid, frequency_hz=3.5e9)
    cmap.save("coverage.png", scene)

Every solver is configured once and called as
``solver(scene, transmitters, receivers_or_grid, frequency_hz=...)``; every result
has ``to_dict()`` and ``save(path)`` and names the same things alike
(``transmitters``, ``receivers``, ``vertices``, ``delay_s``, ``a``). Units are SI
(metres, seconds, hertz, watts); decibels only in names ending ``_db``/``_dbm``.

Scenes and devices
    :func:`load_scene`, :func:`shipped_scenes`, :class:`Scene`, :class:`Transmitter`,
    :class:`Receivers`, :class:`Antenna`; materials: :data:`materials` (the ITU-R
    P.2040 registry), :func:`get_material`, :class:`ConstantMaterial`, :class:`LayerStack`.
Radio paths
    :class:`PathSolver` (-> :class:`PathSet`; ``trace`` -> :class:`PathGeometry`),
    :func:`evaluate` (the physical stage alone), :class:`InteractionType`.
Coverage maps
    :class:`CoverageSolver` (also :class:`RadioMapSolver`, Sionna RT's name),
    :func:`plane_grid`, :func:`point_grid` (-> :class:`CoverageMap`).
Wideband channels
    :func:`channel` (-> :class:`WidebandChannel`) over a traced :class:`PathGeometry`.
Tunnels
    :func:`load_tunnel`; :func:`plan_tunnel` (the method for the geometry, its solver);
    :class:`ImageTunnelSolver` (flat straight walls), :class:`TunnelSolver` (ray
    launching, -> :class:`TunnelPaths`), :class:`HybridTunnelSolver` (rays, then modes);
    :func:`solve_modes` (numerical modes of a lossy cross-section).
Optical wireless
    :class:`OpticalSolver` (-> :class:`ImpulseResponse`), :class:`LambertianSource`,
    :class:`OpticalReceiver`.
Errors
    :class:`RaypathError` (every user-input error), :class:`SceneError`.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, tuple[str, str]] = {
    # scenes and devices
    "load_scene": ("raypath.simulator.io.scenes", "load_scene"),
    "shipped_scenes": ("raypath.simulator.io.scenes", "shipped_scenes"),
    "Scene": ("raypath.simulator.scene.model", "Scene"),
    "MeshObject": ("raypath.simulator.scene.model", "MeshObject"),
    "build_scene": ("raypath.simulator.scene.model", "build_scene"),
    "Transmitter": ("raypath.simulator.scene.devices", "Transmitter"),
    "Receivers": ("raypath.simulator.scene.devices", "Receivers"),
    "Antenna": ("raypath.physics.antennas", "Antenna"),
    "materials": ("raypath.physics.materials", "ITU_MATERIALS"),
    "get_material": ("raypath.physics.materials", "get_material"),
    "ConstantMaterial": ("raypath.physics.materials", "ConstantMaterial"),
    "LayerStack": ("raypath.physics.materials", "LayerStack"),
    # radio paths
    "PathSolver": ("raypath.simulator.paths.solver", "PathSolver"),
    "PathSet": ("raypath.simulator.paths.pathset", "PathSet"),
    "PathGeometry": ("raypath.simulator.paths.geometry", "PathGeometry"),
    "evaluate": ("raypath.simulator.paths.field", "evaluate"),
    "InteractionType": ("raypath.simulator.interactions", "InteractionType"),
    # coverage
    "CoverageSolver": ("raypath.simulator.coverage.solver", "CoverageSolver"),
    "RadioMapSolver": ("raypath.simulator.coverage.solver", "CoverageSolver"),
    "CoverageMap": ("raypath.simulator.coverage.result", "CoverageMap"),
    "plane_grid": ("raypath.simulator.coverage.grid", "plane_grid"),
    "point_grid": ("raypath.simulator.coverage.grid", "point_grid"),
    "Grid": ("raypath.simulator.coverage.grid", "Grid"),
    # wideband
    "channel": ("raypath.simulator.wideband.channel", "channel"),
    "WidebandChannel": ("raypath.simulator.wideband.channel", "WidebandChannel"),
    # tunnels
    "load_tunnel": ("raypath.simulator.io.tunnel_file", "load_tunnel"),
    "TunnelSolver": ("raypath.simulator.tunnel.solver", "TunnelSolver"),
    "TunnelPaths": ("raypath.simulator.tunnel.results", "TunnelPaths"),
    "ImageTunnelSolver": ("raypath.simulator.tunnel.images", "ImageTunnelSolver"),
    "HybridTunnelSolver": ("raypath.simulator.tunnel.hybrid", "HybridTunnelSolver"),
    "plan_tunnel": ("raypath.simulator.tunnel.method", "plan_tunnel"),
    "solve_modes": ("raypath.simulator.tunnel.modes", "solve_modes"),
    # optical
    "OpticalSolver": ("raypath.simulator.optical.solver", "OpticalSolver"),
    "ImpulseResponse": ("raypath.simulator.optical.response", "ImpulseResponse"),
    "LambertianSource": ("raypath.physics.optics", "LambertianSource"),
    "OpticalReceiver": ("raypath.physics.optics", "Receiver"),
    # errors
    "RaypathError": ("raypath.simulator.errors", "RaypathError"),
    "SceneError": ("raypath.simulator.errors", "SceneError"),
}
"""Public name -> (module, attribute), imported on first access (PEP 562)."""

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        module, attribute = _EXPORTS[name]
        value = getattr(importlib.import_module(module), attribute)
        globals()[name] = value          # later accesses skip this function
        return value
    if name == "__version__":
        from raypath.simulator.version import raypath_version

        value = globals()[name] = raypath_version()
        return value
    raise AttributeError(f"module 'raypath' has no attribute {name!r}")


def __dir__() -> list[str]:
    return list(__all__)
