"""|T| and |R| versus frequency for real walls: Sionna-style single slab vs multilayer.

Three walls, 1-40 GHz, at 0 and 45 degrees:

1. ``concrete``: 20 cm of itu_concrete. One homogeneous slab, so both models are the
   exact plane-wave solution: |R| and |T| agree to rounding; the only difference is the
   phase reference of T (Sionna: the slab's faces, no path length; multilayer: a
   free-space path through the wall, a factor exp(+j k0 d cos theta)).
2. ``plaster/brick/plaster``: 13 mm itu_plasterboard / 100 mm itu_brick / 13 mm
   itu_plasterboard, against the single slab a Sionna scene would use: itu_brick of
   the total thickness (126 mm).
3. ``drywall partition``: 12.5 mm itu_plasterboard / 75 mm air / 12.5 mm
   itu_plasterboard, against a single itu_plasterboard slab of 100 mm.

When Sionna RT is importable, its own float32 ``itu_coefficients_single_layer_slab`` is
evaluated on the same slabs and its largest difference to our float64 eqs. 43-44 is
printed too.

Run: ``.venv/bin/python validation/multilayer_wall_plot.py`` (writes
validation/out/multilayer_wall.png).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from raypath.physics.materials import SPEED_OF_LIGHT, LayerStack, Material, get_material
from raypath.physics.multilayer import sionna_slab_coefficients, stack_coefficients

OUT = Path(__file__).resolve().parent / "out"
PLASTER, BRICK, CONCRETE, VACUUM = (get_material(n) for n in
                                    ("itu_plasterboard", "itu_brick", "itu_concrete", "vacuum"))

WALLS: list[tuple[str, LayerStack, Material, float]] = [
    ("concrete 200 mm", LayerStack("concrete", ((CONCRETE, 0.2),)), CONCRETE, 0.2),
    ("plaster 13 / brick 100 / plaster 13 mm",
     LayerStack("ppb", ((PLASTER, 0.013), (BRICK, 0.1), (PLASTER, 0.013))), BRICK, 0.126),
    ("plasterboard 12.5 / air 75 / plasterboard 12.5 mm",
     LayerStack("drywall", ((PLASTER, 0.0125), (VACUUM, 0.075), (PLASTER, 0.0125))),
     PLASTER, 0.1),
]
ANGLES_DEG = (0.0, 45.0)


def db(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20 * np.log10(np.abs(x))


def sionna_float32(eta: np.ndarray, d: float, f: np.ndarray, theta: float):
    """Sionna RT's own single-slab coefficients (float32), or None when not importable."""
    try:
        os.environ.setdefault("DRJIT_LIBLLVM_PATH", "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1")
        import mitsuba as mi

        if mi.variant() is None:
            mi.set_variant("llvm_ad_mono_polarized")
        from sionna.rt.utils import itu_coefficients_single_layer_slab
    except Exception as exc:  # noqa: BLE001 - optional comparison
        print(f"(Sionna RT not available: {exc}; skipping its float32 comparison)")
        return None
    n = f.size
    res = itu_coefficients_single_layer_slab(
        mi.Float(np.full(n, np.cos(theta), np.float32)),
        mi.Complex2f(mi.Float(eta.real.astype(np.float32)), mi.Float(eta.imag.astype(np.float32))),
        mi.Float(np.full(n, d, np.float32)), mi.Float((SPEED_OF_LIGHT / f).astype(np.float32)))
    return [np.array(c.real, float) + 1j * np.array(c.imag, float) for c in res]


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.linspace(1e9, 40e9, 1561)
    k0 = 2 * np.pi * f / SPEED_OF_LIGHT
    fig, axes = plt.subplots(len(WALLS), 2, figsize=(12, 3.4 * len(WALLS)), sharex=True)
    print("max |difference| between the models, 1-40 GHz: of 20 log10|.| [dB] and (of |.|)")
    sionna_diff = 0.0
    for row, (label, stack, slab_material, d) in zip(axes, WALLS):
        for angle_deg, alpha in zip(ANGLES_DEG, (1.0, 0.55)):
            th = np.deg2rad(angle_deg)
            ml = stack_coefficients(stack, f, th)
            eta = slab_material.eta(f)
            sl = sionna_slab_coefficients(eta, d, f, th)
            diffs = {name: np.max(np.abs(db(a) - db(b)))
                     for name, a, b in zip(("R_TE", "R_TM", "T_TE", "T_TM"), ml, sl)}
            lin = {name: np.max(np.abs(np.abs(a) - np.abs(b)))
                   for name, a, b in zip(("R_TE", "R_TM", "T_TE", "T_TM"), ml, sl)}
            line = ", ".join(f"{k} {v:.2g} dB ({lin[k]:.2g} in |.|)" for k, v in diffs.items())
            if len(stack.layers) == 1:
                ref = stack_coefficients(stack, f, th, t_reference="interfaces")
                cplx = max(np.max(np.abs(a - b)) for a, b in zip(ref, sl))
                phase = np.max(np.abs(ml.t_te - sl.t_te * np.exp(1j * k0 * d * np.cos(th))))
                line += (f"; complex, T at the same reference: {cplx:.1e}; "
                         f"T_multilayer = T_sionna exp(+j k0 d cos theta) to {phase:.1e}")
            print(f"  {label}, {angle_deg:g} deg: {line}")
            sio = sionna_float32(eta, d, f, th)
            if sio is not None:
                sionna_diff = max(sionna_diff, max(np.max(np.abs(a - b)) for a, b in zip(sl, sio)))
            for ax, (a_te, a_tm, b_te, b_tm) in zip(
                    row, ((ml.r_te, ml.r_tm, sl.r_te, sl.r_tm),
                          (ml.t_te, ml.t_tm, sl.t_te, sl.t_tm))):
                ax.plot(f / 1e9, db(a_te), "C0-", alpha=alpha, lw=1.2,
                        label=f"multilayer TE {angle_deg:g}°")
                ax.plot(f / 1e9, db(a_tm), "C1-", alpha=alpha, lw=1.2,
                        label=f"multilayer TM {angle_deg:g}°")
                ax.plot(f / 1e9, db(b_te), "C0--", alpha=alpha, lw=1.0,
                        label=f"Sionna slab TE {angle_deg:g}°")
                ax.plot(f / 1e9, db(b_tm), "C1--", alpha=alpha, lw=1.0,
                        label=f"Sionna slab TM {angle_deg:g}°")
        slab_txt = f"slab: {slab_material.name} {d * 1e3:g} mm"
        row[0].set_title(f"|R|: {label} ({slab_txt})", fontsize=9)
        row[1].set_title(f"|T|: {label} ({slab_txt})", fontsize=9)
        for ax in row:
            ax.grid(True, alpha=0.3)
            ax.set_ylabel("dB")
    for ax in axes[-1]:
        ax.set_xlabel("frequency [GHz]")
    axes[0][1].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "multilayer_wall.png"
    fig.savefig(path, dpi=110)
    print(f"plot written to {path}")
    if sionna_diff:
        print(f"our float64 eqs. 43-44 vs Sionna RT's float32 implementation on the same slabs: "
              f"max |difference| {sionna_diff:.1e} (Sionna's float32 rounding)")


if __name__ == "__main__":
    main()
