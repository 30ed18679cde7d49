"""Reflection and transmission coefficients of scene faces, as both physical stages apply them."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from raypath.physics.multilayer import surface_coefficients

ComplexArray = npt.NDArray[np.complex128]


def face_coefficients(scene, face: npt.NDArray[np.int64], theta_rad: npt.NDArray[np.float64],
                      frequencies_hz: npt.NDArray[np.float64], surface_model: str,
                      warnings: list[str] | None = None) -> tuple[ComplexArray, ...]:
    """``(r_te, r_tm, t_te, t_tm)``, each (Q, K), of faces ``face`` (Q,) at local angles
    ``theta_rad`` (Q,) [rad] and frequencies (K,) [Hz].

    ``surface_model`` ``"sionna_slab"`` falls back to the exact stack for layer stacks
    (Sionna's single slab cannot represent them); that fallback and the materials'
    validity-range warnings are appended to ``warnings`` when given.
    """
    out = tuple(np.empty((len(face), len(frequencies_hz)), np.complex128) for _ in range(4))
    mats = scene.faces.material[face]
    for m in np.unique(mats):
        sel = mats == m
        material = scene.materials[int(m)]
        mode = surface_model
        if mode == "sionna_slab" and len(getattr(material, "layers", ())) > 1:
            mode = "multilayer"
            if warnings is not None:
                warnings.append(f"material {material.name!r} has {len(material.layers)} layers: "
                                f"exact multilayer model used (Sionna's single slab cannot "
                                f"represent it)")
        coefficients = surface_coefficients(material, frequencies_hz[None, :],
                                            theta_rad[sel][:, None], mode)
        for dst, src in zip(out, coefficients):
            dst[sel] = src
        if warnings is not None:
            warnings.extend(material.validity_warnings(frequencies_hz))
    return out
