"""Shared fixtures: Sionna RT access (skipped when absent, required when RAYPATH_REQUIRE_SIONNA=1)."""

from __future__ import annotations

import importlib.util
import os

import pytest

LLVM19 = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"


@pytest.fixture()
def captured_figures(monkeypatch):
    """The matplotlib figures turned into PNG bytes during the test, in order (read
    before saving, through raypath.simulator.io.figures.png_bytes)."""
    from raypath.simulator.io import figures

    seen = []
    original = figures.png_bytes

    def capture(fig):
        seen.append(fig)
        return original(fig)

    monkeypatch.setattr(figures, "png_bytes", capture)
    return seen


def sionna_rt():
    """Import and return ``sionna.rt`` on the CPU (LLVM variant), or skip/fail the test.

    Skips when sionna-rt is not installed, unless RAYPATH_REQUIRE_SIONNA=1 (as in CI),
    where a missing Sionna is a failure: the comparisons must run there.
    """
    required = os.environ.get("RAYPATH_REQUIRE_SIONNA") == "1"
    if importlib.util.find_spec("sionna") is None or importlib.util.find_spec("mitsuba") is None:
        if required:
            pytest.fail("sionna-rt is required (RAYPATH_REQUIRE_SIONNA=1) but not installed")
        pytest.skip("sionna-rt not installed (validation extra)")
    if os.path.exists(LLVM19):
        os.environ.setdefault("DRJIT_LIBLLVM_PATH", LLVM19)
    import mitsuba as mi

    if mi.variant() is None:
        mi.set_variant("llvm_ad_mono_polarized")
    import sionna.rt as rt

    return rt


@pytest.fixture(scope="session")
def sionna():
    return sionna_rt()
