"""Barry et al. 1993 configurations A and B: per-bounce h(t), DC gain per order, RMS delay
spread, emitter- vs receiver-side estimators, error versus run time, throughput.

Run: ``.venv/bin/python validation/optical_barry.py [--quick]``. Prints markdown tables
and writes ``validation/out/optical_barry_{a,b}.png`` and
``validation/out/optical_error_vs_time.png``.

- h(t) per order from both estimators (K = 10 bounces, 0.2 ns bins) and their
  difference in units of the combined standard error;
- order 1 against the deterministic quadrature (``first_bounce_quadrature``);
- error versus run time: per-order power (orders 1-3) and the L1 norm of the diffuse
  h(t) against a long independent reference run, for growing path counts;
- one receiver versus 16 and 64 receivers: efficiency ``1 / (variance x CPU time)`` of
  each estimator for the total diffuse power (higher is better; CPU time because
  the machine's cores are shared);
- segments per second against the raw closest-hit and occlusion rates of the same
  ray caster measured in the same run.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from raypath.physics.optics import Receiver
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.optical.montecarlo import trace_emitter, trace_receiver
from raypath.simulator.optical.quadrature import first_bounce_quadrature
from raypath.simulator.optical.setup import make_grid, prepare, scene_devices

OUT = Path(__file__).resolve().parent / "out"
K = 10
DT = 0.2e-9


def run_config(name: str, paths: int):
    scene = load_scene(name)
    sources, receivers = scene_devices(scene)
    opt = prepare(scene, sources, receivers)
    grid = make_grid(scene, sources, receivers, DT, K)
    e = trace_emitter(opt, paths, K, grid, seed=101)
    r = trace_receiver(opt, paths, K, grid, seed=202)
    t0 = time.perf_counter()
    q, _ = first_bounce_quadrature(opt, grid, level=256)
    tq = time.perf_counter() - t0
    return scene, opt, grid, e, r, q[0, 0], tq


def print_orders(name, e, r, q, tq):
    print(f"\n### {name}: power per bounce order (1 W source), K = {K}, "
          f"{e.paths:,} paths each\n")
    print("| order | emitter [W] | ± | receiver [W] | ± | z (e - r) | quadrature [W] |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for k in range(K + 1):
        pe, se = e.power_w[0, 0, k], e.power_stderr_w[0, 0, k]
        pr, sr = r.power_w[0, 0, k], r.power_stderr_w[0, 0, k]
        z = (pe - pr) / math.hypot(se, sr) if se + sr > 0 else 0.0
        qq = f"{q:.5g} ({tq:.2f} s)" if k == 1 else ("exact" if k == 0 else "")
        print(f"| {k} | {pe:.5g} | {se:.2g} | {pr:.5g} | {sr:.2g} | {z:+.2f} | {qq} |")
    te, tr = e.power_w[0, 0].sum(), r.power_w[0, 0].sum()
    print(f"| total | {te:.5g} | {e.total_stderr_w[0, 0]:.2g} | {tr:.5g} | "
          f"{r.total_stderr_w[0, 0]:.2g} | "
          f"{(te - tr) / math.hypot(e.total_stderr_w[0, 0], r.total_stderr_w[0, 0]):+.2f} | |")
    z1e = (e.power_w[0, 0, 1] - q) / e.power_stderr_w[0, 0, 1]
    z1r = (r.power_w[0, 0, 1] - q) / r.power_stderr_w[0, 0, 1]
    print(f"\norder 1 vs quadrature: emitter z = {z1e:+.2f}, receiver z = {z1r:+.2f}")
    print(f"mean delay: emitter {e.mean_delay_s[0, 0] * 1e9:.3f} ns, receiver "
          f"{r.mean_delay_s[0, 0] * 1e9:.3f} ns; RMS delay spread: emitter "
          f"{e.rms_delay_spread_s[0, 0] * 1e9:.3f} ns, receiver "
          f"{r.rms_delay_spread_s[0, 0] * 1e9:.3f} ns (orders 0-{K})")
    diff = e.h_total[0, 0] - r.h_total[0, 0]
    s = np.hypot(e.h_total_stderr[0, 0], r.h_total_stderr[0, 0])
    live = s > 0
    print(f"per-bin total h(t): mean z^2 = {np.mean((diff[live] / s[live]) ** 2):.3f} over "
          f"{live.sum()} bins (1 expected)")
    print(f"run time: emitter {e.seconds:.2f} s ({e.segments / e.seconds:.3g} segments/s), "
          f"receiver {r.seconds:.2f} s ({r.segments / r.seconds:.3g} segments/s)")


def plot_config(name, e, r, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = e.grid.centres_s * 1e9
    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    ax = axes[0]
    for k in range(1, 5):
        line, = ax.plot(t, r.h[0, 0, k], lw=1.0, label=f"order {k} (receiver side)")
        ax.plot(t, e.h[0, 0, k], lw=0.8, ls="--", color=line.get_color(),
                label=f"order {k} (emitter side)")
    ax.plot(t, r.h[0, 0, 1:].sum(axis=0), "k", lw=1.2, label=f"orders 1-{K} (receiver side)")
    ax.set_ylabel("h(t) [1/s]")
    los = r.power_w[0, 0, 0]
    ax.set_title(f"{name}: per-bounce impulse response"
                 + (f" (LOS {los:.3g} W at {r.delay_moments[0, 0, 0, 0] / los * 1e9:.2f} ns, "
                    "not drawn)" if los > 0 else " (no LOS)"), fontsize=10)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    ax = axes[1]
    diff = e.h_total[0, 0] - r.h_total[0, 0]
    s = np.hypot(e.h_total_stderr[0, 0], r.h_total_stderr[0, 0])
    z = np.divide(diff, s, out=np.zeros_like(s), where=s > 0)
    ax.plot(t, z, ".", ms=2)
    ax.axhline(3, color="r", lw=0.6)
    ax.axhline(-3, color="r", lw=0.6)
    ax.set_ylabel("(emitter - receiver) / σ")
    ax.set_xlabel("t [ns]")
    ax.grid(alpha=0.3)
    nz = np.flatnonzero(r.h_total[0, 0] > 1e-3 * r.h_total[0, 0].max())
    ax.set_xlim(0, t[nz[-1]] if len(nz) else t[-1])
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def errors_vs_time(opt, grid, counts, ref):
    """Relative errors of orders 1-3 and L1 error of the diffuse h(t) against ``ref``."""
    rows = []
    ref_p = ref.power_w[0, 0, 1:4]
    ref_h = ref.h[0, 0, 1:].sum(axis=0)
    l1_ref = np.abs(ref_h).sum()
    for method, fn in (("emitter", trace_emitter), ("receiver", trace_receiver)):
        for n in counts:
            cpu = time.process_time()
            res = fn(opt, n, K, grid, seed=1000 + n)
            cpu = time.process_time() - cpu
            rel = np.abs(res.power_w[0, 0, 1:4] - ref_p) / ref_p
            l1 = np.abs(res.h[0, 0, 1:].sum(axis=0) - ref_h).sum() / l1_ref
            pred = res.power_stderr_w[0, 0, 1:4] / ref_p
            rows.append((method, n, res.seconds, cpu, rel, pred, l1))
    return rows


def many_receivers(scene, n_paths):
    """Efficiency 1 / (var x time) of the total diffuse power, for 1, 16 and 64 receivers
    (4 x 4 and 8 x 8 grids at desk height 0.85 m), for the Barry A source (m = 1) and a
    narrow-beam version of it (m = 20, half-power semi-angle 15 degrees)."""
    from raypath.physics.optics import LambertianSource

    sources, receivers = scene_devices(scene)

    def floor_grid(n):
        step = 4.0 / (n - 1)
        return [Receiver(f"rx{a}_{b}", [0.5 + step * a, 0.5 + step * b, 0.85], [0, 0, 1], 1e-4,
                         85.0) for a in range(n) for b in range(n)]

    out = []
    narrow = [LambertianSource("narrow", sources[0].position, sources[0].direction, 20.0, 1.0)]
    cases = [("m = 1", sources, "1", receivers), ("m = 1", sources, "16", floor_grid(4)),
             ("m = 1", sources, "64", floor_grid(8)), ("m = 20", narrow, "1", receivers),
             ("m = 20", narrow, "16", floor_grid(4))]
    for src_label, srcs, label, rxs in cases:
        opt = prepare(scene, srcs, rxs)
        grid = make_grid(scene, srcs, rxs, 1e-9, K, n_pairs=opt.n_pairs)
        for method, fn in (("emitter", trace_emitter), ("receiver", trace_receiver)):
            cpu = time.process_time()
            res = fn(opt, n_paths, K, grid, seed=7)
            cpu = time.process_time() - cpu
            diffuse = res.power_w[0, :, 1:].sum(axis=-1)
            rel = res.total_stderr_w[0] / diffuse  # the LOS term is exact: all error is diffuse
            eff = 1.0 / (np.mean(rel ** 2) * cpu)
            out.append((src_label, label, method, res.seconds, cpu, float(np.mean(rel)), eff))
    return out


def raw_rates(scene):
    """Best-of-5 closest-hit and occlusion rates [segments/s] of the scene's ray caster
    on random in-room rays, batches of 65,536 (the estimators' batch size)."""
    rc = scene.raycaster
    rng = np.random.default_rng(0)
    lo, hi = scene.bounds
    n = 1 << 16
    o = rng.uniform(lo + 0.01, hi - 0.01, (n, 3))
    d = rng.normal(size=(n, 3))
    q = rng.uniform(lo + 0.01, hi - 0.01, (n, 3))
    rc.intersect(o, d)
    best_i = best_o = 0.0
    for _ in range(5):
        t0 = time.perf_counter()
        rc.intersect(o, d, t_min=1e-6)
        best_i = max(best_i, n / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        rc.occluded(o, q)
        best_o = max(best_o, n / (time.perf_counter() - t0))
    return best_i, best_o


class CastTimer:
    """Wraps a scene's ray caster to time the calls into it (outermost calls only)."""

    def __init__(self, rc):
        self.rc, self.seconds, self.depth = rc, 0.0, 0
        for name in ("intersect", "occluded"):
            setattr(rc, name, self._wrap(getattr(rc, name)))

    def _wrap(self, fn):
        def timed(*a, **kw):
            self.depth += 1
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                self.depth -= 1
                if self.depth == 0:
                    self.seconds += time.perf_counter() - t0
        return timed

    def remove(self):
        for name in ("intersect", "occluded"):
            delattr(self.rc, name)


def throughput(scene, opt, grid, paths):
    """Estimator segment rates against the raw rates measured just before and after, and
    the share of the estimators' wall time spent inside the ray caster."""
    before = raw_rates(scene)
    runs = []
    for fn, seed in ((trace_emitter, 5), (trace_receiver, 6)):
        timer = CastTimer(scene.raycaster)
        try:
            res = fn(opt, paths, K, grid, seed=seed)
        finally:
            timer.remove()
        runs.append((res, timer.seconds))
    after = raw_rates(scene)
    rate_i, rate_o = max(before[0], after[0]), max(before[1], after[1])
    print("\n### Throughput (configuration A, same run)\n")
    print(f"raw closest hit {rate_i:.3g} segments/s, raw occlusion {rate_o:.3g} segments/s "
          f"(random rays in the room, best of 5 before and after, batches of 65,536)\n")
    print("| estimator | segments/s | shadow share | segments/s / raw closest-hit | "
          "time in the ray caster |")
    print("|---|---:|---:|---:|---:|")
    for res, cast in runs:
        rate = res.segments / res.seconds
        print(f"| {res.method} side, {res.paths:,} paths | {rate:.3g} | "
              f"{res.shadow_segments / res.segments:.0%} | {rate / rate_i:.2f} | "
              f"{cast / res.seconds:.0%} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer paths (a smoke run)")
    args = ap.parse_args()
    paths = 40_000 if args.quick else 400_000
    OUT.mkdir(parents=True, exist_ok=True)
    results = {}
    for name, label in (("barry1993_a", "Configuration A"), ("barry1993_b", "Configuration B")):
        scene, opt, grid, e, r, q, tq = run_config(name, paths)
        results[name] = (scene, opt, grid, e, r)
        print_orders(label, e, r, q, tq)
        try:
            plot_config(label, e, r, OUT / f"optical_barry_{name[-1]}.png")
        except ImportError:
            print("(matplotlib missing: no plot)")

    scene, opt, grid, e, r = results["barry1993_a"]
    throughput(scene, opt, grid, 100_000 if args.quick else 400_000)

    print("\n### Error versus run time (configuration A)\n")
    ref_n = 200_000 if args.quick else 2_000_000
    ref = trace_receiver(opt, ref_n, K, grid, seed=999_999)
    print(f"reference: receiver side, {ref_n:,} paths, independent seed, {ref.seconds:.1f} s; "
          f"its own relative errors (orders 1-3): "
          + ", ".join(f"{x:.2e}" for x in ref.power_stderr_w[0, 0, 1:4] / ref.power_w[0, 0, 1:4]))
    counts = [1_000, 4_000, 16_000, 64_000] if args.quick else [1_000, 4_000, 16_000, 64_000,
                                                                256_000]
    rows = errors_vs_time(opt, grid, counts, ref)
    print("\n| method | paths | wall [s] | CPU [s] | rel. error order 1 / 2 / 3 | predicted σ/P "
          "order 1 / 2 / 3 | L1 error of diffuse h(t) |")
    print("|---|---:|---:|---:|---|---|---:|")
    for method, n, sec, cpu, rel, pred, l1 in rows:
        print(f"| {method} | {n:,} | {sec:.3f} | {cpu:.3f} | "
              + " / ".join(f"{x:.2e}" for x in rel)
              + " | " + " / ".join(f"{x:.2e}" for x in pred) + f" | {l1:.3f} |")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for method, marker in (("emitter", "o"), ("receiver", "s")):
            sel = [x for x in rows if x[0] == method]
            sec = [x[2] for x in sel]
            axes[0].loglog(sec, [x[4][0] for x in sel], marker + "-", label=f"{method}, order 1")
            axes[0].loglog(sec, [x[5][0] for x in sel], marker + ":", alpha=0.5,
                           label=f"{method}, predicted σ")
            axes[1].loglog(sec, [x[6] for x in sel], marker + "-", label=method)
        axes[0].set_xlabel("wall time [s]")
        axes[0].set_ylabel("relative error of the order-1 power")
        axes[1].set_xlabel("wall time [s]")
        axes[1].set_ylabel("L1 error of diffuse h(t) (relative)")
        for ax in axes:
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=8)
        fig.suptitle("Barry configuration A, K = 10, 0.2 ns bins", fontsize=10)
        fig.tight_layout()
        fig.savefig(OUT / "optical_error_vs_time.png", dpi=110)
        plt.close(fig)
    except ImportError:
        pass

    print("\n### One receiver versus many (configuration A room and source)\n")
    print("| source | receivers | method | wall [s] | CPU [s] | mean rel. error of diffuse "
          "power | efficiency 1/(rel.var x CPU s) |")
    print("|---|---|---|---:|---:|---:|---:|")
    for src, label, method, sec, cpu, rel, eff in many_receivers(scene, 20_000 if args.quick
                                                                 else 100_000):
        print(f"| {src} | {label} | {method} | {sec:.2f} | {cpu:.2f} | {rel:.2e} | {eff:.3g} |")


if __name__ == "__main__":
    main()
