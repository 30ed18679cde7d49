"""Wideband CFR against Sionna RT's ``Paths.cfr`` over 100 MHz at 3.5 GHz (validation/cfr_vs_sionna.py).

Same scene files, iso/V antennas, depth 3, Sionna's single slab on both sides.
Sionna's cfr is frequency-flat (coefficients at ``scene.frequency``): compared
with raypath's frequency-flat option on the whole band, and with raypath's
frequency-dependent CFR at frequencies where Sionna is re-run. Within 0.5 dB
wherever both are above -40 dB relative to the peak, on the paths both tools
find (Sionna's shooting can miss one, see SIONNA.md).
"""

from __future__ import annotations

import pytest

from references import sionna_cfr as cfr_vs_sionna


@pytest.mark.sionna
@pytest.mark.parametrize("name", ["box", "simple_street_canyon"])
def test_cfr_agrees_with_sionna_within_half_a_db(sionna, name):
    r = cfr_vs_sionna.compare(sionna, name, 201, refraction=False, per_frequency=3)
    assert r["only_sionna"] == 0 and r["matched"] >= 10
    assert r["common_fraction"] > 0.9                # most of the band is above -40 dB
    assert r["common_flat_max_db"] < 0.5
    assert r["common_per_frequency_max_db"] < 0.5
    if r["only_raypath"] == 0:
        assert r["all_flat_max_db"] < 0.5
