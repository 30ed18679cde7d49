"""The model names of the physical stage: surface models and lossy-wedge diffraction models.

Light (no numpy): the CLI's help and the API's validation list them without importing
the physics.
"""

from __future__ import annotations

from typing import Literal

SurfaceModel = Literal["sionna_slab", "multilayer"]
SURFACE_MODELS = ("sionna_slab", "multilayer")
"""``sionna_slab``: Sionna RT's single slab (ITU-R P.2040-3 eqs. 43-44); ``multilayer``:
the exact layer stack (:mod:`raypath.physics.multilayer`)."""

DiffractionModel = Literal["luebbers", "holm", "pec", "sionna"]
DIFFRACTION_MODELS = ("luebbers", "holm", "pec", "sionna")
"""Lossy-wedge UTD coefficients (:mod:`raypath.simulator.paths.diffraction_field`)."""
