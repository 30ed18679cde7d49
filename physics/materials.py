"""Radio materials: ITU-R P.2040 building materials, constant materials, layer stacks.

Conventions
-----------
- Frequencies in hertz [Hz]; conductivities in siemens per metre [S/m];
  thicknesses in metres [m].
- Time-harmonic factor exp(+j 2 pi f t), so the complex relative permittivity is
  ``eta = eps_r - j sigma / (2 pi f eps_0)`` (ITU-R P.2040-3 eq. 9b).
- The ITU model (P.2040-3 Section 2.1.4, eqs. 28-29) is
  ``eps_r = a f_GHz^b`` and ``sigma = c f_GHz^d``.

The coefficient table is ITU-R P.2040-3 (08/2023), Table 3, entered in the
same order and under the same names as Sionna RT 2.2 (``itu_concrete`` ...), so
that both tools use identical material values. Where the table gives several
frequency ranges for a material, the first range (in table order) that contains
the frequency is used, as Sionna RT does. Outside every range the nearest range
is extrapolated and a warning names the material, the frequency and the
validity ranges: this is an explicit choice reported in result metadata
(:func:`validity_warnings`), never a silent one.

References
----------
.. [1] ITU-R P.2040-3, "Effects of building materials and structures on
   radiowave propagation above about 100 MHz", 08/2023, Table 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np
import numpy.typing as npt

from raypath.physics.keys import suggestion, unknown_key_message

EPSILON_0 = 8.8541878128e-12
"""Vacuum permittivity [F/m] (CODATA 2018)."""
SPEED_OF_LIGHT = 299_792_458.0
"""Speed of light in vacuum [m/s]."""

ITU_P2040_REVISION = "ITU-R P.2040-3 (08/2023), Table 3"
"""The revision of the ITU-R P.2040 coefficient table used by every ITU material."""

DEFAULT_THICKNESS_M = 0.1
"""Slab thickness [m] of a material whose scene does not give one (Sionna RT's default)."""

ArrayLike = npt.ArrayLike
FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]


class UnknownMaterialError(KeyError):
    """A material name that is not in the registry; the message lists the known names."""

    def __str__(self) -> str:  # KeyError quotes its argument; show the message plainly
        return str(self.args[0]) if self.args else ""


class MaterialParameterError(ValueError):
    """Material parameters outside their physical domain (eps_r < 1, sigma < 0, ...)."""


# name: ((f_min_GHz, f_max_GHz, a, b, c, d), ...)
# eps_r = a * f_GHz**b [1]; sigma = c * f_GHz**d [S/m]; ranges in table order.
_ITU_TABLE_3: dict[str, tuple[tuple[float, float, float, float, float, float], ...]] = {
    "vacuum": ((0.001, 100.0, 1.0, 0.0, 0.0, 0.0),),
    "concrete": ((1.0, 100.0, 5.24, 0.0, 0.0462, 0.7822),
                 (110.0, 330.0, 5.17, 0.0, 0.0145, 1.0900)),
    "brick": ((1.0, 40.0, 3.91, 0.0, 0.0238, 0.16),
              (110.0, 330.0, 4.15, 0.0, 0.0006, 1.5712)),
    "plasterboard": ((1.0, 100.0, 2.73, 0.0, 0.0085, 0.9395),
                     (110.0, 330.0, 2.56, 0.0, 0.0001, 1.7799),
                     (100.0, 400.0, 2.65, 0.0, 0.0002, 1.598)),
    "wood": ((0.001, 100.0, 1.99, 0.0, 0.0047, 1.0718),
             (110.0, 330.0, 1.82, 0.0, 0.0040, 1.0761),
             (100.0, 400.0, 2.1183, 0.0, 0.0055, 1.1113)),
    "glass": ((0.1, 100.0, 6.31, 0.0, 0.0036, 1.3394),
              (220.0, 450.0, 5.79, 0.0, 0.0004, 1.658),
              (100.0, 400.0, 6.5767, 0.0, 0.0012, 1.4697)),
    "clear_acrylic": ((110.0, 330.0, 2.58, 0.0, 0.0001, 1.6524),),
    "ceiling_board": ((1.0, 100.0, 1.48, 0.0, 0.0011, 1.0750),
                      (220.0, 450.0, 1.52, 0.0, 0.0029, 1.029),
                      (100.0, 400.0, 1.2567, 0.0, 0.00013, 1.454)),
    "chipboard": ((1.0, 100.0, 2.58, 0.0, 0.0217, 0.7800),
                  (100.0, 200.0, 2.16, 0.0, 0.0023, 1.359)),
    "plywood": ((1.0, 40.0, 2.71, 0.0, 0.33, 0.0),
                (110.0, 330.0, 1.94, 0.0, 0.0067, 0.9982),
                (100.0, 400.0, 2.17, 0.0, 0.0063, 1.045)),
    "marble": ((1.0, 60.0, 7.074, 0.0, 0.0055, 0.9262),
               (110.0, 330.0, 7.94, 0.0, 0.0001, 1.7330),
               (100.0, 400.0, 8.62, 0.0, 0.0027, 1.15)),
    "floorboard": ((50.0, 100.0, 3.66, 0.0, 0.0044, 1.3515),
                   (220.0, 300.0, 5.27, 0.0, 2.22e-17, 7.3413),
                   (300.0, 400.0, 5.27, 0.0, 0.0003, 2.0298),
                   (400.0, 450.0, 5.27, 0.0, 49.8726, 0.0),
                   (100.0, 400.0, 3.1575, 0.0, 0.001675, 1.32775)),
    "vinyl_tile": ((1.0, 40.0, 3.62, 0.0, 0.0051, 0.8422),),
    "carpet_tile": ((1.0, 40.0, 2.08, 0.0, 0.0009, 0.8200),),
    "asphalt_concrete": ((1.0, 40.0, 4.83, 0.0, 0.0108, 1.3969),),
    "metal": ((1.0, 100.0, 1.0, 0.0, 1e7, 0.0),),
    "very_dry_ground": ((1.0, 10.0, 3.0, 0.0, 0.00015, 2.52),),
    "medium_dry_ground": ((1.0, 10.0, 15.0, -0.1, 0.035, 1.63),),
    "wet_ground": ((1.0, 10.0, 30.0, -0.4, 0.15, 1.30),),
}


def complex_relative_permittivity(eps_r: ArrayLike, sigma_s_per_m: ArrayLike,
                                  frequency_hz: ArrayLike) -> ComplexArray:
    """Complex relative permittivity ``eta = eps_r - j sigma / (2 pi f eps_0)`` [1].

    Parameters
    ----------
    eps_r : array_like
        Real relative permittivity [1].
    sigma_s_per_m : array_like
        Conductivity [S/m].
    frequency_hz : array_like
        Frequency [Hz], > 0. Broadcasts against the other arguments.
    """
    f = np.asarray(frequency_hz, dtype=np.float64)
    if np.any(~(f > 0)):
        raise ValueError("frequency_hz must be positive and finite")
    return np.asarray(eps_r, np.float64) - 1j * np.asarray(sigma_s_per_m, np.float64) / (
        2.0 * np.pi * f * EPSILON_0)


@dataclass(frozen=True)
class FrequencyRange:
    """A closed frequency interval [f_min_hz, f_max_hz] in hertz."""

    f_min_hz: float
    f_max_hz: float

    def contains(self, frequency_hz: ArrayLike) -> npt.NDArray[np.bool_]:
        f = np.asarray(frequency_hz, dtype=np.float64)
        return (f >= self.f_min_hz) & (f <= self.f_max_hz)

    def __str__(self) -> str:
        return f"{self.f_min_hz / 1e9:g}-{self.f_max_hz / 1e9:g} GHz"


@dataclass(frozen=True)
class Material:
    """Base class of a homogeneous radio material.

    Subclasses give ``eps_r(f)`` [1] and ``sigma(f)`` [S/m] as functions of the
    frequency in hertz, vectorised over numpy arrays. ``thickness_m`` is the slab
    thickness used by the single-slab (Sionna RT compatible) interaction model.
    """

    name: str
    thickness_m: float = DEFAULT_THICKNESS_M

    def eps_r(self, frequency_hz: ArrayLike) -> FloatArray:  # pragma: no cover - abstract
        raise NotImplementedError

    def sigma(self, frequency_hz: ArrayLike) -> FloatArray:  # pragma: no cover - abstract
        raise NotImplementedError

    def eta(self, frequency_hz: ArrayLike) -> ComplexArray:
        """Complex relative permittivity eta(f) [1] (see module conventions)."""
        return complex_relative_permittivity(self.eps_r(frequency_hz), self.sigma(frequency_hz),
                                             frequency_hz)

    @property
    def validity(self) -> tuple[FrequencyRange, ...]:
        """Frequency ranges where the model is valid (empty tuple: valid everywhere)."""
        return ()

    def validity_warnings(self, frequency_hz: ArrayLike) -> list[str]:
        """Warnings for frequencies outside the validity ranges (empty when all are valid)."""
        ranges = self.validity
        if not ranges:
            return []
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=np.float64))
        inside = np.zeros(f.shape, dtype=bool)
        for r in ranges:
            inside |= r.contains(f)
        if inside.all():
            return []
        bad = f[~inside]
        listed = ", ".join(str(r) for r in ranges)
        return [f"material {self.name!r}: {bad.size} frequency value(s) outside its "
                f"validity range ({listed}; {ITU_P2040_REVISION}), e.g. {bad[0] / 1e9:g} GHz; "
                f"extrapolated from the nearest range"]

    def with_thickness(self, thickness_m: float) -> "Material":
        """A copy of this material with another slab thickness [m]."""
        _check_thickness(thickness_m, self.name)
        return _replace(self, thickness_m=float(thickness_m))

    def describe(self) -> dict:
        """A JSON-serialisable description (used in content hashes and the API)."""
        return {"kind": type(self).__name__, "name": self.name, "thickness_m": self.thickness_m}


def _replace(obj, **changes):
    import dataclasses
    return dataclasses.replace(obj, **changes)


def _check_thickness(thickness_m: float, name: str) -> None:
    if not np.isfinite(thickness_m) or thickness_m < 0:
        raise MaterialParameterError(
            f"material {name!r}: thickness must be a finite value >= 0 m, got {thickness_m!r}")


@dataclass(frozen=True)
class ItuMaterial(Material):
    """An ITU-R P.2040-3 Table 3 material: eps_r = a f^b, sigma = c f^d (f in GHz).

    ``ranges`` holds ``(f_min_GHz, f_max_GHz, a, b, c, d)`` rows in table order.
    """

    ranges: tuple[tuple[float, float, float, float, float, float], ...] = field(default=())

    @property
    def validity(self) -> tuple[FrequencyRange, ...]:
        return tuple(FrequencyRange(r[0] * 1e9, r[1] * 1e9) for r in self.ranges)

    def _coefficients(self, frequency_hz: ArrayLike) -> tuple[FloatArray, ...]:
        f_ghz = np.asarray(frequency_hz, dtype=np.float64) / 1e9
        if np.any(~(f_ghz > 0)) or np.any(~np.isfinite(f_ghz)):
            raise ValueError(f"material {self.name!r}: frequency_hz must be positive and finite")
        rows = np.asarray(self.ranges, dtype=np.float64)
        lo, hi = rows[:, 0], rows[:, 1]
        inside = (f_ghz[..., None] >= lo) & (f_ghz[..., None] <= hi)
        first = np.argmax(inside, axis=-1)
        # Outside every range: the nearest range in log-frequency (explicit extrapolation).
        log_gap = np.maximum(np.log(lo) - np.log(f_ghz[..., None]),
                             np.log(f_ghz[..., None]) - np.log(hi))
        nearest = np.argmin(log_gap, axis=-1)
        row = np.where(inside.any(axis=-1), first, nearest)
        a, b, c, d = (rows[row, k] for k in range(2, 6))
        return f_ghz, a, b, c, d

    def eps_r(self, frequency_hz: ArrayLike) -> FloatArray:
        f_ghz, a, b, _, _ = self._coefficients(frequency_hz)
        return a * f_ghz ** b

    def sigma(self, frequency_hz: ArrayLike) -> FloatArray:
        f_ghz, _, _, c, d = self._coefficients(frequency_hz)
        return c * f_ghz ** d

    def describe(self) -> dict:
        return {**super().describe(), "itu_type": self.name.removeprefix("itu_"),
                "revision": ITU_P2040_REVISION}


@dataclass(frozen=True)
class ConstantMaterial(Material):
    """A user material with frequency-independent eps_r [1] and sigma [S/m]."""

    relative_permittivity: float = 1.0
    conductivity_s_per_m: float = 0.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.relative_permittivity) or self.relative_permittivity < 1.0:
            raise MaterialParameterError(
                f"material {self.name!r}: eps_r must be finite and >= 1, "
                f"got {self.relative_permittivity!r}")
        if not np.isfinite(self.conductivity_s_per_m) or self.conductivity_s_per_m < 0.0:
            raise MaterialParameterError(
                f"material {self.name!r}: sigma must be finite and >= 0 S/m, "
                f"got {self.conductivity_s_per_m!r}")
        _check_thickness(self.thickness_m, self.name)

    def eps_r(self, frequency_hz: ArrayLike) -> FloatArray:
        return np.full(np.shape(frequency_hz), self.relative_permittivity)

    def sigma(self, frequency_hz: ArrayLike) -> FloatArray:
        return np.full(np.shape(frequency_hz), self.conductivity_s_per_m)

    def describe(self) -> dict:
        return {**super().describe(), "eps_r": self.relative_permittivity,
                "sigma_s_per_m": self.conductivity_s_per_m}


@dataclass(frozen=True)
class LayerStack:
    """A wall made of parallel planar layers, listed from the front face to the back face.

    Attributes
    ----------
    name : str
        Name of the stack (used as the material name of the faces that carry it).
    layers : tuple of (Material, float)
        ``(material, thickness_m)`` pairs [m], front to back. Thickness 0 is allowed
        (an identity layer).
    """

    name: str
    layers: tuple[tuple[Material, float], ...]

    def __post_init__(self) -> None:
        if not self.layers:
            raise MaterialParameterError(f"layer stack {self.name!r} has no layers")
        for material, thickness in self.layers:
            if not isinstance(material, Material):
                raise MaterialParameterError(
                    f"layer stack {self.name!r}: layer material must be a Material, "
                    f"got {type(material).__name__}")
            _check_thickness(thickness, f"{self.name}/{material.name}")

    @property
    def thickness_m(self) -> float:
        """Total thickness [m]."""
        return float(sum(t for _, t in self.layers))

    @property
    def thicknesses_m(self) -> FloatArray:
        """Layer thicknesses [m], shape (n_layers,)."""
        return np.array([t for _, t in self.layers], dtype=np.float64)

    def eta(self, frequency_hz: ArrayLike) -> ComplexArray:
        """Complex relative permittivities, shape ``frequency_hz.shape + (n_layers,)``."""
        return np.stack([m.eta(frequency_hz) for m, _ in self.layers], axis=-1)

    def validity_warnings(self, frequency_hz: ArrayLike) -> list[str]:
        out: list[str] = []
        for m, _ in self.layers:
            for w in m.validity_warnings(frequency_hz):
                if w not in out:
                    out.append(w)
        return out

    def describe(self) -> dict:
        return {"kind": "LayerStack", "name": self.name,
                "layers": [{**m.describe(), "thickness_m": t} for m, t in self.layers]}


SurfaceMaterial = Material | LayerStack
"""What a face can carry: a homogeneous slab material or a layer stack."""


class MaterialRegistry:
    """Materials registered explicitly by name (no lookup in globals)."""

    def __init__(self, materials: Iterable[Material] = ()) -> None:
        self._by_name: dict[str, Material] = {}
        for m in materials:
            self.register(m)

    def register(self, material: Material) -> None:
        if material.name in self._by_name:
            raise ValueError(f"material {material.name!r} is already registered")
        self._by_name[material.name] = material

    def names(self) -> list[str]:
        return sorted(self._by_name)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def get(self, name: str) -> Material:
        """The material registered under ``name``; ``UnknownMaterialError`` lists the known ones."""
        try:
            return self._by_name[name]
        except KeyError:
            raise UnknownMaterialError(
                f"unknown material {name!r}{suggestion(name, self.names())}; known materials: "
                f"{', '.join(self.names())}") from None

    def items(self) -> Mapping[str, Material]:
        return dict(self._by_name)


ITU_MATERIALS = MaterialRegistry(
    ItuMaterial(name=f"itu_{key}", ranges=rows) for key, rows in _ITU_TABLE_3.items())
"""The ITU-R P.2040-3 materials, under Sionna RT's names (``itu_concrete``, ...)."""


def get_material(name: str, thickness_m: float | None = None) -> Material:
    """A registered material by name, optionally with another slab thickness [m].

    Accepts Sionna RT's ITU names with or without the ``itu_`` prefix
    (``itu_concrete`` or ``concrete``).
    """
    key = name if name in ITU_MATERIALS or f"itu_{name}" not in ITU_MATERIALS else f"itu_{name}"
    material = ITU_MATERIALS.get(key)
    return material if thickness_m is None else material.with_thickness(thickness_m)


def material_from_spec(spec: str | Mapping | Sequence, name: str = "user",
                       known: Mapping[str, SurfaceMaterial] | None = None) -> SurfaceMaterial:
    """Build a material from a scene-file specification.

    Accepted forms:

    - ``"itu_brick"`` (or any name in ``known``);
    - ``{"material": "itu_brick", "thickness": 0.2}``;
    - ``{"eps_r": 4.5, "sigma": 0.02, "thickness": 0.2}`` (constant user material);
    - ``{"layers": [["itu_plasterboard", 0.013], ["vacuum", 0.05], ...]}``, or a bare
      list of ``[material, thickness_m]`` pairs (a layer stack).
    """
    known = known or {}
    if isinstance(spec, str):
        return known[spec] if spec in known else get_material(spec)
    if isinstance(spec, Sequence):
        spec = {"layers": spec}
    if not isinstance(spec, Mapping):
        raise MaterialParameterError(f"material {name!r}: unsupported specification {spec!r}")
    message = unknown_key_message(spec, MATERIAL_SPEC_KEYS, f"material {name!r}")
    if message:
        raise MaterialParameterError(message)
    thickness = spec.get("thickness", spec.get("thickness_m"))
    if thickness is not None:
        thickness = _spec_number(thickness, name, "thickness", "m")
    if "layers" in spec:
        if not isinstance(spec["layers"], Sequence) or isinstance(spec["layers"], str):
            raise MaterialParameterError(f"layer stack {name!r}: layers must be a list of "
                                         f"[material, thickness_m]")
        layers = []
        for item in spec["layers"]:
            if not (isinstance(item, Sequence) and not isinstance(item, str) and len(item) == 2):
                raise MaterialParameterError(
                    f"layer stack {name!r}: each layer is [material, thickness_m], got {item!r}")
            layer = material_from_spec(item[0], name=f"{name}/{item[0]}", known=known)
            if isinstance(layer, LayerStack):
                raise MaterialParameterError(f"layer stack {name!r}: layers cannot be stacks")
            layers.append((layer, _spec_number(item[1], name, "layer thickness", "m")))
        return LayerStack(name=name, layers=tuple(layers))
    if "eps_r" in spec:
        return ConstantMaterial(name=name,
                                relative_permittivity=_spec_number(spec["eps_r"], name, "eps_r",
                                                                   "1"),
                                conductivity_s_per_m=_spec_number(spec.get("sigma", 0.0), name,
                                                                  "sigma", "S/m"),
                                thickness_m=float(DEFAULT_THICKNESS_M if thickness is None
                                                  else thickness))
    if "material" in spec:
        base = material_from_spec(spec["material"], name=name, known=known)
        if thickness is None or isinstance(base, LayerStack):
            return base
        return base.with_thickness(float(thickness))
    raise MaterialParameterError(
        f"material {name!r}: give a name, {{eps_r, sigma[, thickness]}} or {{layers: [...]}}; "
        f"got {dict(spec)!r}")


MATERIAL_SPEC_KEYS = ("material", "eps_r", "sigma", "thickness", "thickness_m", "layers")
"""The keys of a material mapping in scene files."""


def _spec_number(value, name: str, field: str, unit: str) -> float:
    """A finite number from a material specification, or a MaterialParameterError naming
    the field and its unit."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise MaterialParameterError(f"material {name!r}: {field} must be a number [{unit}], "
                                     f"got {value!r}") from None
    if not math.isfinite(x):
        raise MaterialParameterError(f"material {name!r}: {field} must be finite [{unit}], "
                                     f"got {value!r}")
    return x
