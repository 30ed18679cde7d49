"""Run Sionna RT's PathSolver on the same scene and devices, for side-by-side comparison.

Imports sionna-rt lazily (the ``validation`` extra). Returns plain numpy arrays so
that tests and validation scripts compare paths without touching Dr.Jit types.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

LLVM19 = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"

SIONNA_CODES = {1: "R", 4: "T", 8: "D"}
"""Sionna's InteractionType bits for specular reflection, refraction and diffraction."""


def import_sionna_rt():
    """Import ``sionna.rt`` on the CPU (LLVM variant); a clear error if the extra is missing."""
    if os.path.exists(LLVM19):
        os.environ.setdefault("DRJIT_LIBLLVM_PATH", LLVM19)
    try:
        import mitsuba as mi
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("Sionna RT comparisons need the 'validation' extra "
                          "(pip install raypath[validation])") from exc
    if mi.variant() is None:
        mi.set_variant("llvm_ad_mono_polarized")
    import sionna.rt as rt

    return rt


@dataclass(frozen=True)
class SionnaPaths:
    """Sionna's valid paths, flattened like a PathSet: one entry per (rx, path)."""

    rx: npt.NDArray[np.int64]
    letters: list[tuple[str, ...]]
    vertices: list[npt.NDArray[np.float64]]
    delay_s: npt.NDArray[np.float64]
    a: npt.NDArray[np.complex128]


SIONNA_PATTERNS = {"iso": "iso", "dipole": "dipole", "hw_dipole": "hw_dipole",
                   "tr38901": "tr38901"}


def sionna_scene(rt, name: str, frequency_hz: float, tx_antenna=None, rx_antenna=None):
    """A shipped Sionna scene with single-element arrays (default iso/V at both ends).

    ``tx_antenna``/``rx_antenna`` are :class:`raypath.physics.antennas.Antenna` with a
    registered pattern and polarisation "V" or "H" (Sionna's single-slant names).
    """
    scene = rt.load_scene(getattr(rt.scene, name), merge_shapes=False)
    scene.frequency = frequency_hz

    def array(antenna):
        pattern = "iso" if antenna is None else SIONNA_PATTERNS[antenna.pattern]
        pol = "V" if antenna is None else antenna.polarization
        return rt.PlanarArray(num_rows=1, num_cols=1, vertical_spacing=0.5,
                              horizontal_spacing=0.5, pattern=pattern, polarization=pol)

    scene.tx_array = array(tx_antenna)
    scene.rx_array = array(rx_antenna)
    return scene


def set_devices(rt, scene, tx, receivers, tx_orientation=(0.0, 0.0, 0.0),
                rx_orientation=(0.0, 0.0, 0.0)) -> None:
    for name in list(scene.transmitters):
        scene.remove(name)
    for name in list(scene.receivers):
        scene.remove(name)
    scene.add(rt.Transmitter(name="tx", position=[float(c) for c in tx],
                             orientation=[float(c) for c in tx_orientation]))
    for i, r in enumerate(np.asarray(receivers, float)):
        scene.add(rt.Receiver(name=f"rx{i}", position=[float(c) for c in r],
                              orientation=[float(c) for c in rx_orientation]))


def run_path_solver(rt, scene, max_depth: int, refraction: bool,
                    samples_per_src: int = 1_000_000, solver=None, diffraction: bool = False,
                    edge_diffraction: bool = False, diffraction_lit_region: bool = True):
    solver = solver or rt.PathSolver()
    return solver(scene, max_depth=max_depth, los=True, specular_reflection=True,
                  diffuse_reflection=False, refraction=refraction, diffraction=diffraction,
                  edge_diffraction=edge_diffraction,
                  diffraction_lit_region=diffraction_lit_region,
                  synthetic_array=True, samples_per_src=samples_per_src)


def flatten(paths) -> SionnaPaths:
    """Valid paths of a single-transmitter, single-antenna Sionna ``Paths``."""
    a_re, a_im = paths.a
    a = (np.array(a_re) + 1j * np.array(a_im))[:, 0, 0, 0, :]        # [rx, path]
    tau = np.array(paths.tau)[:, 0, :]
    valid = np.array(paths.valid)[:, 0, :]
    inter = np.array(paths.interactions)[:, :, 0, :]                   # [depth, rx, path]
    vert = np.array(paths.vertices)[:, :, 0, :, :]                     # [depth, rx, path, 3]
    rx, letters, verts, delay, coef = [], [], [], [], []
    for r, p in zip(*np.nonzero(valid)):
        codes = inter[:, r, p]
        n = int(np.count_nonzero(codes))
        letters.append(tuple(SIONNA_CODES.get(int(c), "?") for c in codes[:n]))
        verts.append(vert[:n, r, p].astype(np.float64))
        rx.append(r)
        delay.append(tau[r, p])
        coef.append(a[r, p])
    return SionnaPaths(np.array(rx, dtype=np.int64), letters, verts,
                       np.array(delay, dtype=np.float64), np.array(coef, dtype=np.complex128))


def match(ours, theirs: SionnaPaths, tolerance_m: float):
    """Pairs (i_ours, j_sionna) with the same receiver, interaction letters and vertices.

    Returns ``(pairs, only_ours, only_sionna)`` (lists of indices).
    """
    pairs, used = [], set()
    for i in range(ours.num_paths):
        letters = tuple(ours.interaction_letters(i))
        v = ours.vertices[i, :ours.num_interactions[i]]
        best = None
        for j in np.flatnonzero(theirs.rx == ours.rx[i]):
            if j in used or theirs.letters[j] != letters:
                continue
            if len(v) and np.max(np.abs(theirs.vertices[j] - v)) > tolerance_m:
                continue
            best = j
            break
        if best is not None:
            used.add(best)
            pairs.append((i, best))
    only_ours = sorted(set(range(ours.num_paths)) - {p[0] for p in pairs})
    only_sionna = sorted(set(range(len(theirs.rx))) - used)
    return pairs, only_ours, only_sionna
