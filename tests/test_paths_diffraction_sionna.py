"""First-order diffracted paths against Sionna RT 2.2, run side by side (marker ``sionna``).

On simple_wedge and simple_street_canyon, with and without the lit region, every
diffracted path Sionna finds is found by raypath on the same edge with the
diffraction point within 1e-6 of the scene size, the same delay (1e-6
relative) and, in the ``sionna`` diffraction model (Sionna's own lossy-wedge
combination), the same gain within 0.5 dB; raypath finds no diffracted path that
Sionna misses. The cases are those of ``validation/diffraction_vs_sionna.py``.
"""

from __future__ import annotations

import pytest

from references import sionna_diffraction as dvs


@pytest.mark.sionna
@pytest.mark.parametrize("lit_region", [True, False], ids=["lit_region", "shadow_only"])
@pytest.mark.parametrize("name", list(dvs.CASES))
def test_first_order_diffraction_matches_sionna(sionna, name, lit_region):
    row = dvs.compare(sionna, name, lit_region)
    assert row["matched"] >= 2
    assert row["only_sionna"] == 0 and row["only_raypath"] == 0, row
    assert row["point_rel"] < 1e-6
    assert row["delay_rel"] < 1e-6
    assert row["gain_db_sionna_model"] < 0.5
    assert row["phase_rad_sionna_model"] < 0.01
