"""Wideband CFR: raypath against Sionna RT 2.2's ``Paths.cfr``, side by side.

Scenes ``box`` and ``simple_street_canyon`` (Sionna's own files), isotropic V
antennas, depth 3 (specular reflections, and with transmissions when
``--refraction``), Sionna's single-slab material model on both sides, a 100 MHz
band centred on 3.5 GHz.

Sionna's ``Paths.cfr`` takes the path coefficients at ``scene.frequency`` and
varies only the delay phase across the band: it is frequency-flat. Its
frequencies are baseband offsets from ``scene.frequency`` (its ``cir`` already
carries ``exp(-j 2 pi f_c tau)``), so it is called with ``f - f_c``. Three
comparisons are made, each on |H| [dB] wherever both are above -40 dB relative
to the peak of the receiver's response (the Done-when criterion: within 0.5 dB):

``flat``
    raypath ``frequency_flat=True`` against Sionna's ``cfr`` (same model).
``full``
    raypath's frequency-dependent CFR (materials and lambda / (4 pi) at each
    frequency) against Sionna's frequency-flat ``cfr``: the size of the
    frequency-flat approximation over the band.
``per-frequency``
    Sionna's PathSolver re-run with ``scene.frequency`` set to each of a few
    frequencies of the band, its ``cfr`` at that frequency, against raypath's
    frequency-dependent CFR there (both fully frequency-dependent).

Usage::

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 \\
        .venv/bin/python validation/cfr_vs_sionna.py [--points 1001] [--refraction]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from raypath.simulator.sionna_bridge import (import_sionna_rt)
from references.sionna_cfr import CASES, compare  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=1001)
    ap.add_argument("--refraction", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    rt = import_sionna_rt()
    rows = [compare(rt, name, args.points, args.refraction) for name in CASES]
    print("| scene | paths raypath / Sionna (both) | paths summed | flat vs Sionna cfr [dB] | "
          "per-frequency: full vs Sionna re-run [dB] | full vs Sionna cfr [dB] | "
          "flat vs full (raypath) [dB] | samples compared |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        for label in ("all", "common"):
            print(f"| {r['scene']}{' (with T)' if r['refraction'] else ''} | "
                  f"{r['paths_raypath']} / {r['paths_sionna']} ({r['matched']}) | {label} | "
                  f"{r[label + '_flat_max_db']:.4f} | {r[label + '_per_frequency_max_db']:.4f} | "
                  f"{r[label + '_full_max_db']:.3f} | {r[label + '_flat_vs_full_max_db']:.3f} | "
                  f"{100 * r[label + '_fraction']:.1f} % |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
