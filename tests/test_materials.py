"""ITU-R P.2040-3 materials against the table's own values, Sionna RT, and bad input."""

import numpy as np
import pytest

from raypath.physics.materials import (EPSILON_0, ITU_MATERIALS, ITU_P2040_REVISION,
                                       ConstantMaterial, LayerStack, MaterialParameterError,
                                       UnknownMaterialError, get_material, material_from_spec)

# Values computed by hand from P.2040-3 Table 3 (eps_r = a f^b, sigma = c f^d, f in GHz).
TABLE_VALUES = [
    # name, f_GHz, eps_r, sigma [S/m]
    ("itu_concrete", 1.0, 5.24, 0.0462),
    ("itu_concrete", 10.0, 5.24, 0.0462 * 10 ** 0.7822),
    ("itu_brick", 2.0, 3.91, 0.0238 * 2 ** 0.16),
    ("itu_brick", 28.0, 3.91, 0.0238 * 28 ** 0.16),
    ("itu_glass", 0.5, 6.31, 0.0036 * 0.5 ** 1.3394),
    ("itu_glass", 300.0, 5.79, 0.0004 * 300 ** 1.658),
    ("itu_wet_ground", 1.0, 30.0, 0.15),
    ("itu_wet_ground", 5.0, 30.0 * 5 ** -0.4, 0.15 * 5 ** 1.30),
    ("itu_metal", 3.5, 1.0, 1e7),
    ("itu_medium_dry_ground", 3.0, 15.0 * 3 ** -0.1, 0.035 * 3 ** 1.63),
]

SIONNA_SET = ["vacuum", "concrete", "brick", "plasterboard", "wood", "glass", "ceiling_board",
              "chipboard", "plywood", "marble", "floorboard", "metal", "very_dry_ground",
              "medium_dry_ground", "wet_ground"]


@pytest.mark.parametrize("name,f_ghz,eps_r,sigma", TABLE_VALUES)
def test_table_values(name, f_ghz, eps_r, sigma):
    m = get_material(name)
    assert m.eps_r(f_ghz * 1e9) == pytest.approx(eps_r, rel=1e-12)
    assert m.sigma(f_ghz * 1e9) == pytest.approx(sigma, rel=1e-12)
    eta = m.eta(f_ghz * 1e9)
    assert eta.real == pytest.approx(eps_r, rel=1e-12)
    assert -eta.imag == pytest.approx(sigma / (2 * np.pi * f_ghz * 1e9 * EPSILON_0), rel=1e-12)


def test_sionna_names_present():
    for key in SIONNA_SET:
        assert f"itu_{key}" in ITU_MATERIALS
        assert get_material(key) is get_material(f"itu_{key}")


def test_vectorised_over_frequency_and_ranges():
    m = get_material("itu_plasterboard")
    f = np.array([1e9, 50e9, 150e9, 350e9])
    sigma = m.sigma(f)
    assert sigma.shape == (4,)
    # 150 GHz lies in the second row (110-330 GHz), 350 GHz only in the third (100-400 GHz).
    assert sigma[2] == pytest.approx(0.0001 * 150 ** 1.7799)
    assert sigma[3] == pytest.approx(0.0002 * 350 ** 1.598)


def test_out_of_range_warns_not_silently():
    m = get_material("itu_brick")
    assert m.validity_warnings(3.5e9) == []
    (warning,) = m.validity_warnings([3.5e9, 60e9])
    assert "itu_brick" in warning and "60 GHz" in warning and ITU_P2040_REVISION in warning
    # extrapolation is from the nearest range and stays finite
    assert np.isfinite(m.sigma(60e9))


def test_unknown_material_lists_known():
    with pytest.raises(UnknownMaterialError) as err:
        get_material("unobtainium")
    assert "itu_concrete" in str(err.value) and "unobtainium" in str(err.value)


@pytest.mark.parametrize("kwargs", [dict(relative_permittivity=0.5),
                                    dict(conductivity_s_per_m=-1.0),
                                    dict(relative_permittivity=float("nan")),
                                    dict(thickness_m=-0.1)])
def test_constant_material_rejects_unphysical(kwargs):
    with pytest.raises(MaterialParameterError):
        ConstantMaterial(name="bad", **kwargs)


def test_bad_frequency():
    with pytest.raises(ValueError):
        get_material("itu_concrete").eps_r(-1.0)
    with pytest.raises(ValueError):
        get_material("itu_concrete").eta(0.0)


def test_layer_stack_from_spec():
    stack = material_from_spec([["itu_plasterboard", 0.013], ["itu_brick", 0.1],
                                ["itu_plasterboard", 0.013]], name="wall")
    assert isinstance(stack, LayerStack)
    assert stack.thickness_m == pytest.approx(0.126)
    assert stack.eta(np.array([1e9, 2e9])).shape == (2, 3)
    with pytest.raises(MaterialParameterError):
        material_from_spec([["itu_brick", -0.1]], name="bad")
    user = material_from_spec({"eps_r": 4.0, "sigma": 0.01, "thickness": 0.2}, name="paint")
    assert user.eta(1e9).real == 4.0 and user.thickness_m == 0.2


@pytest.mark.sionna
@pytest.mark.parametrize("f_hz", [3.5e9, 28e9])
def test_against_sionna_itu_table(sionna, f_hz):
    from sionna.rt.radio_materials.itu import itu_material

    for key in SIONNA_SET:
        m = get_material(key)
        if m.validity_warnings(f_hz):
            continue
        eps, sigma = itu_material(key, f_hz)
        assert m.eps_r(f_hz) == pytest.approx(float(eps[0] if hasattr(eps, "__len__") else eps),
                                              rel=1e-6)
        assert m.sigma(f_hz) == pytest.approx(
            float(sigma[0] if hasattr(sigma, "__len__") else sigma), rel=1e-6)
