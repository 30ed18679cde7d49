"""Speed of the multilayer coefficients: 10,000 frequencies x 100 angles, 5-layer wall.

Target (issue 5): under 1 s for the whole grid. Baselines measured in the same run:

- a naive per-element loop (the same Rouard recursion in scalar Python ``cmath``),
  timed on a random sample of the grid and scaled to the grid size;
- the textbook characteristic (transfer) matrix, vectorised in numpy: as fast, but
  it multiplies growing exponentials, so it overflows for thick lossy layers (shown
  at the end) while the recursion does not.

Run: ``.venv/bin/python validation/multilayer_speed.py``
"""

from __future__ import annotations

import cmath
import math
import time

import numpy as np

from timing import best_of

from raypath.physics.materials import SPEED_OF_LIGHT, ConstantMaterial, LayerStack, get_material
from raypath.physics.multilayer import stack_coefficients

N_FREQ, N_ANGLE, N_SAMPLE, REPEATS = 10_000, 100, 2_000, 3

WALL = LayerStack("cavity_wall", (
    (get_material("itu_plasterboard"), 0.0125), (get_material("itu_brick"), 0.1),
    (get_material("vacuum"), 0.05), (get_material("itu_brick"), 0.1),
    (get_material("itu_plasterboard"), 0.0125)))


def scalar_rouard(etas: list[complex], ds: list[float], f: float, theta: float):
    """Per-element reference loop: the same recursion, one (f, theta) at a time."""
    k0 = 2 * math.pi * f / SPEED_OF_LIGHT
    cos2 = math.cos(theta) ** 2
    media = [1.0 + 0j, *etas, 1.0 + 0j]
    u = []
    for e in media:
        w = cmath.sqrt((e - 1.0) + cos2)
        u.append(-w if w.imag > 0 else w)
    out = []
    for tm in (False, True):
        def r(i, j):
            a, b = (media[j] * u[i], media[i] * u[j]) if tm else (u[i], u[j])
            return (a - b) / (a + b)
        gamma = r(len(media) - 2, len(media) - 1)
        t = 1 + gamma
        phase = 0j
        for j in range(len(media) - 3, -1, -1):
            e = cmath.exp(-2j * k0 * ds[j] * u[j + 1])
            phase += k0 * ds[j] * (u[j + 1] - u[0])
            rj = r(j, j + 1)
            den = 1 + rj * gamma * e
            gamma = (rj + gamma * e) / den
            t *= (1 + rj) / den
        out.append((gamma, t * cmath.exp(-1j * phase)))
    return out[0][0], out[1][0], out[0][1], out[1][1]


def characteristic_matrix(eta: np.ndarray, ds: np.ndarray, f: np.ndarray, theta: np.ndarray):
    """Textbook transfer matrix (TE only), vectorised; overflows for thick lossy layers."""
    k0 = 2 * np.pi * f / SPEED_OF_LIGHT
    kx2 = np.sin(theta) ** 2
    kz0 = k0 * np.cos(theta)
    shape = np.broadcast_shapes(k0.shape, kx2.shape)
    m11, m12 = np.ones(shape, complex), np.zeros(shape, complex)
    m21, m22 = np.zeros(shape, complex), np.ones(shape, complex)
    for j, d in enumerate(ds):
        kz = k0 * np.sqrt(eta[..., j] - kx2)
        c, s = np.cos(kz * d), np.sin(kz * d)
        a12, a21 = 1j * s / kz, 1j * kz * s
        m11, m12, m21, m22 = m11 * c + m12 * a21, m11 * a12 + m12 * c, \
            m21 * c + m22 * a21, m21 * a12 + m22 * c
    den = kz0 * m11 + kz0 * kz0 * m12 + m21 + kz0 * m22
    r = (kz0 * m11 + kz0 * kz0 * m12 - m21 - kz0 * m22) / den
    t = 2 * kz0 / den * np.exp(1j * kz0 * ds.sum())
    return r, t




def main() -> None:
    f = np.linspace(1e9, 40e9, N_FREQ)[:, None]
    theta = np.deg2rad(np.linspace(0.0, 89.9, N_ANGLE))[None, :]
    n = N_FREQ * N_ANGLE

    t_vec = best_of(lambda: stack_coefficients(WALL, f, theta), REPEATS)
    c = stack_coefficients(WALL, f, theta)
    print(f"multilayer (Rouard, numpy): {N_FREQ} freq x {N_ANGLE} angles x "
          f"{len(WALL.layers)} layers = {n:,} (f, theta) pairs, TE+TM R and T: "
          f"{t_vec:.3f} s (best of {REPEATS}), {t_vec / n * 1e9:.0f} ns per pair "
          f"[target < 1 s: {'met' if t_vec < 1 else 'NOT met'}]")

    rng = np.random.default_rng(0)
    fi = rng.integers(0, N_FREQ, N_SAMPLE)
    ai = rng.integers(0, N_ANGLE, N_SAMPLE)
    ds = list(WALL.thicknesses_m)
    eta_all = WALL.eta(f[:, 0])                     # (N_FREQ, n_layers)
    t0 = time.perf_counter()
    loop = [scalar_rouard(list(eta_all[i]), ds, f[i, 0], theta[0, k]) for i, k in zip(fi, ai)]
    t_loop = (time.perf_counter() - t0) * n / N_SAMPLE
    diff = max(abs(complex(x[i, k]) - y) for (i, k, vals) in zip(fi, ai, loop)
               for x, y in zip(c, vals))
    print(f"naive per-element loop (cmath, {N_SAMPLE} samples, scaled): {t_loop:.1f} s for the "
          f"grid -> speed-up {t_loop / t_vec:.0f}x; max |difference| {diff:.1e}")

    eta_grid = WALL.eta(f)
    t_tm = best_of(lambda: characteristic_matrix(eta_grid, WALL.thicknesses_m, f, theta), REPEATS)
    r_cm, t_cm = characteristic_matrix(eta_grid, WALL.thicknesses_m, f, theta)
    d_cm = max(np.max(abs(r_cm - c.r_te)), np.max(abs(t_cm - c.t_te)))
    print(f"characteristic matrix (numpy, TE only): {t_tm:.3f} s -> ratio "
          f"(multilayer TE+TM / transfer-matrix TE) {t_vec / t_tm:.2f}; "
          f"max |difference| {d_cm:.1e}")

    lossy = np.array([[5.0 - 3.0j]])                  # 1 m of 10 S/m at 60 GHz, eps_r 5
    with np.errstate(all="ignore"):
        r_bad, t_bad = characteristic_matrix(lossy[..., None], np.array([1.0]),
                                             np.array([[60e9]]), np.array([[0.3]]))
    ok = stack_coefficients(ConstantMaterial("lossy", 1.0, relative_permittivity=5.0,
                                             conductivity_s_per_m=10.0), 60e9, 0.3)
    print(f"1 m, 10 S/m, 60 GHz: transfer matrix R = {complex(r_bad[0, 0])}, "
          f"T = {complex(t_bad[0, 0])}; multilayer R = {complex(ok.r_te):.6f}, "
          f"T = {complex(ok.t_te)}")


if __name__ == "__main__":
    main()
