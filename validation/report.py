"""`make validate`: run every comparison and benchmark and write validation/REPORT.md.

Each section of :mod:`sections` computes its comparison (raypath against Sionna RT run
in this process, closed forms, exact solutions, published data), with a stated
tolerance, and returns a table, its verdict (PASS or FAIL) and its figures. This
driver runs them, caches each section's result by its parameters, the content hash
of the scenes it used and a hash of the engine's source (so re-running after a change
re-runs only what the change can affect), and writes the report: the date, the
machine, the software versions, a summary of verdicts and one part per section.

Usage::

    .venv/bin/python validation/report.py                 # full report -> validation/REPORT.md
    .venv/bin/python validation/report.py --quick         # small scenes, low orders (CI)
    .venv/bin/python validation/report.py --only paths_sionna optics_barry --out /tmp/r
    .venv/bin/python validation/report.py --refresh       # ignore the cache

Exit status 1 when a section fails (its verdict or an exception, reported in the file).
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import inspect
import json
import os
import platform
import sys
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

LLVM19 = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"
PACKAGES = ("raypath", "sionna-rt", "mitsuba", "drjit", "numpy", "scipy", "embreex", "numba",
            "shapely")
ENGINE_DIRS = ("physics", "visibility", "simulator", "references", "validation")


def engine_hash() -> str:
    """SHA-256 (16 hex) of the Python sources of the engine, the references and the
    validation scripts the sections import (the sections' own code is hashed per
    section, :func:`cache_key`)."""
    h = hashlib.sha256()
    for folder in ENGINE_DIRS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.name in ("report.py", "sections.py") and path.parent.name == "validation":
                continue
            h.update(str(path.relative_to(ROOT)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def versions() -> dict[str, str]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    out["python"] = platform.python_version()
    return out


def machine() -> dict[str, str]:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": str(os.cpu_count()), "system": platform.platform()}


def cache_key(section, quick: bool, code: str) -> str:
    try:
        source = inspect.getsource(section.compute).encode()
    except (OSError, TypeError):                 # defined where no source file exists
        source = section.compute.__code__.co_code
    own = hashlib.sha256(source).hexdigest()[:16]
    text = json.dumps({"section": section.name, "quick": quick, "params": section.params(quick),
                       "scenes": section.scene_hashes(), "code": code, "own": own},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def run_section(section, quick: bool, cache_dir: Path, figures: Path, code: str,
                refresh: bool) -> dict:
    """The section's result (from the cache when its key matches), with its run time."""
    key = cache_key(section, quick, code)
    cached = cache_dir / f"{section.name}-{key}.json"
    if cached.is_file() and not refresh:
        result = json.loads(cached.read_text())
        if all((figures / f).is_file() for f in result.get("figures", [])):
            result["cached"] = True
            return result
    t0 = time.perf_counter()
    try:
        result = section.run(quick, figures)
        result["error"] = None
    except Exception:                                       # reported, never hidden
        result = {"rows": [], "verdict": False, "summary": "the section raised an exception",
                  "figures": [], "error": traceback.format_exc(limit=-8)}
    result["seconds"] = time.perf_counter() - t0
    result["cached"] = False
    if result["error"] is None:
        cache_dir.mkdir(parents=True, exist_ok=True)
        cached.write_text(json.dumps(result, default=float))
    return result


def table(rows: list[dict], columns: list[str] | None = None) -> str:
    if not rows:
        return "(no rows)\n"
    columns = columns or list(rows[0])

    def cell(v) -> str:
        if v is None:
            return ""
        if isinstance(v, bool):
            return "yes" if v else "no"
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v).replace("|", "\\|")

    lines = ["| " + " | ".join(c.replace("|", "\\|") for c in columns) + " |",
             "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(r.get(c)) for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def write_report(path: Path, results: list[tuple], quick: bool, figures_rel: str) -> None:
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    v, m = versions(), machine()
    passed = sum(1 for _, r in results if r["verdict"])
    out = ["# raypath validation report", "",
           f"Generated {now} by `validation/report.py{' --quick' if quick else ''}` "
           f"(`make validate`); {passed} of {len(results)} sections pass.", "",
           f"Machine: {m['cpu']}, {m['cores']} cores, {m['system']}. Timings are wall times "
           "on this shared machine; ratios are taken within one run.", "",
           "Versions: " + ", ".join(f"{k} {val}" for k, val in v.items()) + ".", "",
           "| section | verdict | tolerance | time [s] |", "|---|---|---|---:|"]
    for s, r in results:
        mark = "PASS" if r["verdict"] else "**FAIL**"
        cached = " (cached)" if r.get("cached") else ""
        tolerance = s.tolerance.replace("|", "\\|")
        out.append(f"| [{s.title}](#{s.name}) | {mark} | {tolerance} | "
                   f"{r['seconds']:.1f}{cached} |")
    out.append("")
    for s, r in results:
        out += [f'<a id="{s.name}"></a>', f"## {s.title}", "",
                f"**Compared**: {s.compared}", "", f"**Reference**: {s.reference}", "",
                f"**Tolerance**: {s.tolerance}", "",
                f"**Verdict**: {'PASS' if r['verdict'] else '**FAIL**'}: {r['summary']}", ""]
        if r.get("error"):
            out += ["```", r["error"].rstrip(), "```", ""]
        if r["rows"]:
            out.append(table(r["rows"], r.get("columns")))
        for note in r.get("notes", []):
            out += [note, ""]
        for fig in r.get("figures", []):
            out += [f"![{s.title}]({figures_rel}/{fig})", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(out))


def main(argv=None) -> int:
    import sections

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small scenes, low orders")
    parser.add_argument("--only", nargs="*", metavar="SECTION",
                        help=f"sections to run: {', '.join(s.name for s in sections.SECTIONS)}")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent,
                        help="folder of REPORT.md and report/ (figures); default validation/")
    parser.add_argument("--refresh", action="store_true", help="ignore the cache")
    args = parser.parse_args(argv)
    if os.path.exists(LLVM19):
        os.environ.setdefault("DRJIT_LIBLLVM_PATH", LLVM19)
    chosen = sections.SECTIONS
    if args.only:
        unknown = set(args.only) - {s.name for s in chosen}
        if unknown:
            parser.error(f"unknown sections {sorted(unknown)}")
        chosen = [s for s in chosen if s.name in args.only]
    figures = args.out / "report"
    figures.mkdir(parents=True, exist_ok=True)
    cache_dir = Path(__file__).parent / "out" / "cache"
    code = engine_hash()
    results = []
    for s in chosen:
        print(f"validate: {s.name} ...", file=sys.stderr, flush=True)
        r = run_section(s, args.quick, cache_dir, figures, code, args.refresh)
        print(f"validate: {s.name}: {'PASS' if r['verdict'] else 'FAIL'} "
              f"({r['seconds']:.1f} s{', cached' if r['cached'] else ''}) {r['summary']}",
              file=sys.stderr, flush=True)
        results.append((s, r))
    report = args.out / "REPORT.md"
    write_report(report, results, args.quick, "report")
    print(f"wrote {report}", file=sys.stderr)
    return 0 if all(r["verdict"] for _, r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
