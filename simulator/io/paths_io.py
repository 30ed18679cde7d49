"""Writers (and a JSON reader) for :class:`raypath.simulator.paths.pathset.PathSet`.

JSON (small results)::

    {"frequency_hz": f, "tx": [x, y, z], "receivers": [[x, y, z], ...],
     "paths": [{"rx": i, "interactions": ["R", ...], "primitives": [face, ...],
                "vertices": [[x, y, z], ...], "delay_s": tau, "a": [re, im],
                "gain_db": g}, ...],
     "metadata": {...}}

``gain_db`` is ``null`` where ``a`` is exactly 0 (no sentinel). npz holds every
array of the PathSet under its attribute name plus ``metadata_json``; CSV has
one row per path. Units: metres, seconds, hertz, radians, dB.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from raypath.simulator.errors import RaypathError
from raypath.simulator.io.files import json_compatible, write_atomic

if TYPE_CHECKING:
    from raypath.simulator.paths.pathset import PathSet

ARRAY_FIELDS = ("transmitters", "receivers", "rx", "num_interactions", "types", "primitives",
                "interaction_mask", "vertices", "length_m", "delay_s", "a", "jones",
                "theta_t", "phi_t", "theta_r", "phi_r")
CSV_COLUMNS = ("rx", "interactions", "primitives", "delay_s", "length_m", "a_re", "a_im",
               "gain_db", "theta_t_rad", "phi_t_rad", "theta_r_rad", "phi_r_rad", "vertices")


def path_records(ps: PathSet, limit: int | None = None) -> list[dict]:
    """One JSON-ready dict per path (the ``paths`` list of the JSON schema), for the first
    ``limit`` paths (default: all)."""
    gain = ps.gain_db
    out = []
    for i in range(ps.num_paths if limit is None else min(limit, ps.num_paths)):
        n = int(ps.num_interactions[i])
        out.append({"rx": int(ps.rx[i]), "interactions": ps.interaction_letters(i),
                    "primitives": [int(p) for p in ps.primitives[i, :n]],
                    "vertices": ps.vertices[i, :n].tolist(),
                    "delay_s": float(ps.delay_s[i]),
                    "a": [float(ps.a[i].real), float(ps.a[i].imag)],
                    "gain_db": float(gain[i]) if np.isfinite(gain[i]) else None})
    return out


def pathset_to_json(ps: PathSet, limit: int | None = None) -> dict:
    """The JSON document of a path set (schema in the module docstring), listing the first
    ``limit`` paths (default: all)."""
    return {"frequency_hz": float(ps.frequency_hz), "tx": ps.transmitters[0].tolist(),
            "receivers": ps.receivers.tolist(), "paths": path_records(ps, limit),
            "metadata": json_compatible(ps.metadata)}


MAX_JSON_PATHS = 20_000
"""``paths.json`` of a results folder lists at most this many paths (``paths.npz``: all)."""


def summarised_json(ps: PathSet, max_paths: int = MAX_JSON_PATHS) -> tuple[dict, str | None]:
    """The JSON document of ``ps`` listing at most ``max_paths`` paths, and the warning to
    give when it lists fewer than all (None otherwise). A shortened document says so in
    its ``truncated`` entry."""
    doc = pathset_to_json(ps, max_paths)
    if ps.num_paths <= max_paths:
        return doc, None
    doc["truncated"] = {"paths_listed": max_paths, "paths": ps.num_paths,
                        "all_in": "paths.npz"}
    return doc, shortened_note(ps.num_paths, max_paths)


def shortened_note(num_paths: int, max_paths: int = MAX_JSON_PATHS) -> str | None:
    """The warning for a ``paths.json`` of ``num_paths`` paths (None when it lists all)."""
    if num_paths <= max_paths:
        return None
    return (f"paths.json lists the first {max_paths:,} of {num_paths:,} paths "
            f"(paths.npz holds them all)")


def write_paths_json(ps: PathSet, path: str | Path) -> None:
    write_atomic(Path(path), (json.dumps(pathset_to_json(ps)) + "\n").encode())


def paths_npz_bytes(ps: PathSet) -> bytes:
    """The ``.npz`` file of a path set: every array under its attribute name, plus
    ``frequency_hz`` and ``metadata_json``."""
    arrays = {name: getattr(ps, name) for name in ARRAY_FIELDS}
    buf = io.BytesIO()
    np.savez_compressed(buf, frequency_hz=np.float64(ps.frequency_hz),
                        metadata_json=np.array(json.dumps(json_compatible(ps.metadata))), **arrays)
    return buf.getvalue()


def write_paths_npz(ps: PathSet, path: str | Path) -> None:
    write_atomic(Path(path), paths_npz_bytes(ps))


def read_paths_arrays(path: str | Path) -> dict:
    """The keyword arguments of a :class:`PathSet` stored by :func:`write_paths_npz`
    (use :meth:`PathSet.load`)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            kw = {name: z[name] for name in ARRAY_FIELDS if name in z.files}
            if "transmitters" not in kw and "transmitter" in z.files:   # files before 0.2
                kw["transmitters"] = z["transmitter"]
            missing = sorted(set(ARRAY_FIELDS) - set(kw))
            if missing or "frequency_hz" not in z.files:
                raise RaypathError(f"{path}: not a raypath paths file (missing "
                                   f"{', '.join(missing) or 'frequency_hz'})")
            return dict(kw, frequency_hz=float(z["frequency_hz"]),
                        metadata=json.loads(str(z["metadata_json"])))
    except (OSError, ValueError) as exc:
        raise RaypathError(f"{path}: cannot read paths ({exc})") from None


def paths_csv_text(ps: PathSet) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for rec, i in zip(path_records(ps), range(ps.num_paths)):
        w.writerow([rec["rx"], "-".join(rec["interactions"]) or "LOS",
                    ";".join(str(p) for p in rec["primitives"]), repr(rec["delay_s"]),
                    repr(float(ps.length_m[i])), repr(rec["a"][0]), repr(rec["a"][1]),
                    "" if rec["gain_db"] is None else repr(rec["gain_db"]),
                    repr(float(ps.theta_t[i])), repr(float(ps.phi_t[i])),
                    repr(float(ps.theta_r[i])), repr(float(ps.phi_r[i])),
                    ";".join(" ".join(repr(c) for c in v) for v in rec["vertices"])])
    return buf.getvalue()


def write_paths_csv(ps: PathSet, path: str | Path) -> None:
    write_atomic(Path(path), paths_csv_text(ps).encode())


WRITERS = {".json": write_paths_json, ".npz": write_paths_npz, ".csv": write_paths_csv}


def write_paths(ps: PathSet, path: str | Path) -> None:
    """Write by suffix: ``.json``, ``.npz`` or ``.csv``."""
    suffix = Path(path).suffix.lower()
    if suffix not in WRITERS:
        raise RaypathError(f"unknown output format {suffix!r} for {path}; use "
                           f"{', '.join(WRITERS)}")
    WRITERS[suffix](ps, path)


def read_points_csv(path: str | Path) -> np.ndarray:
    """Receiver points from a CSV of x,y,z rows [m] (an optional header line is skipped)."""
    rows = []
    text = Path(path).read_text().splitlines()
    for n, line in enumerate(text, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = [p.strip() for p in line.replace(";", ",").split(",")]
        try:
            vals = [float(p) for p in parts[:3]]
        except ValueError:
            if n == 1:
                continue          # header
            raise RaypathError(f"{path}:{n}: expected x,y,z numbers, got {line!r}") from None
        if len(parts) < 3:
            raise RaypathError(f"{path}:{n}: expected x,y,z, got {line!r}")
        rows.append(vals)
    if not rows:
        raise RaypathError(f"{path}: no receiver points")
    return np.asarray(rows, dtype=np.float64)
