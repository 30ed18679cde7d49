"""First-order diffracted paths: raypath against Sionna RT 2.2, run side by side.

For each scene (simple_wedge, simple_street_canyon), with and without the lit
region, both tools trace depth-1 paths (LOS, one reflection, one diffraction;
no refraction, free edges diffract: Sionna's ``edge_diffraction=True``), and
raypath evaluates them with ``diffraction_model="sionna"`` (Sionna's own
lossy-wedge combination) and ``"luebbers"`` (the textbook default). Every
diffracted path of Sionna is matched to raypath's by receiver, edge and
diffraction point; the table gives, over the matched paths, the largest
diffraction-point distance (relative to the scene size), delay difference
(relative), gain difference [dB] in each model and phase difference of ``a``
[rad] in the sionna model; and the paths found by one tool only.

Run: ``DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 \\
.venv/bin/python validation/diffraction_vs_sionna.py [--json out.json]``
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from raypath.simulator.sionna_bridge import (import_sionna_rt)
from references.sionna_diffraction import CASES, compare  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    rt = import_sionna_rt()
    rows = [compare(rt, name, lit) for name in CASES for lit in (True, False)]
    cols = ["scene", "lit_region", "matched", "only_raypath", "only_sionna", "point_rel",
            "delay_rel", "gain_db_sionna_model", "phase_rad_sionna_model", "gain_db_luebbers"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(f"{r.get(c):.3g}" if isinstance(r.get(c), float) else str(r.get(c))
                                for c in cols) + " |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
