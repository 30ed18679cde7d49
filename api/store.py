"""Durable job and scene store: SQLite in the data directory, result files beside it.

Every state change is one transaction. A job writes its files into a staging folder
(``jobs/<id>/.attempt-<n>``) and publishes them with :meth:`JobStore.commit`, which
renames the folder to ``jobs/<id>/result`` inside the transaction that checks that the
store still says this attempt is running: a job cancelled, failed by a restart or
overtaken by a later attempt can never publish. After a crash or ``kill -9`` the
restarted server kills the recorded process groups of ``running`` jobs
(:mod:`raypath.api.workers`) and then calls :meth:`JobStore.recover`, which marks them
``failed``; ``queued`` jobs stay queued and run.

Every job and uploaded scene has an *owner* (the API key's name, ``""`` without keys).
Uploaded scenes are stored once per content and listed per owner; scenes registered
by a shipped or Sionna name are public.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import time
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Literal

JobState = Literal["queued", "running", "done", "failed", "cancelled"]
TERMINAL = ("done", "failed", "cancelled")
ACTIVE = ("queued", "running")
RESULT_DIR = "result"
STAGING_PREFIX = ".attempt-"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    state TEXT NOT NULL,
    progress REAL NOT NULL DEFAULT 0,
    request TEXT NOT NULL,
    created REAL NOT NULL,
    started REAL,
    finished REAL,
    error TEXT,
    error_kind TEXT,
    timings TEXT,
    owner TEXT NOT NULL DEFAULT '',
    scene_id TEXT,
    attempt INTEGER NOT NULL DEFAULT 0,
    pid INTEGER,
    pid_start TEXT
);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state, created);
CREATE INDEX IF NOT EXISTS jobs_owner ON jobs(owner, state);
CREATE TABLE IF NOT EXISTS scenes (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    source TEXT NOT NULL,
    file TEXT,
    summary TEXT NOT NULL,
    created REAL NOT NULL,
    bytes INTEGER NOT NULL DEFAULT 0,
    last_used REAL NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS scenes_source ON scenes(source);
CREATE TABLE IF NOT EXISTS scene_owners (
    scene_id TEXT NOT NULL,
    owner TEXT NOT NULL,
    PRIMARY KEY (scene_id, owner)
);
"""


class QuotaError(Exception):
    """A submission or upload over one of the owner's quotas (message names it)."""


class JobStore:
    """Jobs and scenes of one data directory (safe to open from several processes)."""

    def __init__(self, data_dir: Path) -> None:
        self.data_dir = Path(data_dir)
        self.data_dir.mkdir(parents=True, exist_ok=True)
        (self.data_dir / "jobs").mkdir(exist_ok=True)
        (self.data_dir / "scenes").mkdir(exist_ok=True)
        self.db_path = self.data_dir / "raypath.sqlite3"
        with self._connect() as db:
            db.executescript(_SCHEMA)

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        db = sqlite3.connect(self.db_path, timeout=30.0, isolation_level=None)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=FULL")
            db.row_factory = sqlite3.Row
            yield db
        finally:
            db.close()

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        with self._connect() as db:
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise

    # -------------------------------------------------------------------- jobs
    def job_dir(self, job_id: str) -> Path:
        return self.data_dir / "jobs" / job_id

    def result_dir(self, job_id: str) -> Path:
        return self.job_dir(job_id) / RESULT_DIR

    def staging_dir(self, job_id: str, attempt: int) -> Path:
        return self.job_dir(job_id) / f"{STAGING_PREFIX}{attempt}"

    def submit(self, kind: str, request: dict[str, Any], max_queue: int, owner: str = "",
               scene_id: str | None = None, max_queue_per_key: int | None = None) -> str:
        """Queue a job and return its id. QuotaError (nothing stored) when ``max_queue``
        jobs are queued, the owner has ``max_queue_per_key`` queued, or the scene is gone."""
        job_id = uuid.uuid4().hex
        with self._transaction() as db:
            (queued,) = db.execute("SELECT COUNT(*) FROM jobs WHERE state='queued'").fetchone()
            if queued >= max_queue:
                raise QuotaError(f"the job queue is full ({max_queue} queued; "
                                 f"RAYPATH_MAX_QUEUE); retry later")
            if max_queue_per_key is not None:
                (mine,) = db.execute("SELECT COUNT(*) FROM jobs WHERE state='queued' AND "
                                     "owner=?", (owner,)).fetchone()
                if mine >= max_queue_per_key:
                    raise QuotaError(f"this key has {mine} queued jobs, its quota "
                                     f"(RAYPATH_MAX_QUEUE_PER_KEY); retry later")
            now = time.time()
            if scene_id is not None:
                cur = db.execute("UPDATE scenes SET last_used=? WHERE id=?", (now, scene_id))
                if cur.rowcount != 1:
                    raise QuotaError("the scene was removed meanwhile; register it again")
            db.execute("INSERT INTO jobs (id, kind, state, request, created, owner, scene_id) "
                       "VALUES (?, ?, 'queued', ?, ?, ?, ?)",
                       (job_id, kind, json.dumps(request), now, owner, scene_id))
        return job_id

    def get(self, job_id: str, owner: str | None = None) -> dict[str, Any] | None:
        """The job, or None when there is none (or, given ``owner``, not this owner's)."""
        with self._connect() as db:
            row = db.execute("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone()
        if row is None or (owner is not None and row["owner"] != owner):
            return None
        return _job(row)

    def claim_next(self) -> dict[str, Any] | None:
        """Move the oldest queued job to ``running`` (a new attempt) and return it."""
        with self._transaction() as db:
            row = db.execute("SELECT * FROM jobs WHERE state='queued' ORDER BY created LIMIT 1"
                             ).fetchone()
            if row is None:
                return None
            db.execute("UPDATE jobs SET state='running', started=?, progress=0, "
                       "attempt=attempt+1, pid=NULL, pid_start=NULL WHERE id=?",
                       (time.time(), row["id"]))
        return self.get(row["id"])

    def set_process(self, job_id: str, attempt: int, pid: int, pid_start: str | None) -> None:
        """Record the process (group leader) running an attempt, for reaping after a crash."""
        with self._transaction() as db:
            db.execute("UPDATE jobs SET pid=?, pid_start=? WHERE id=? AND attempt=?",
                       (pid, pid_start, job_id, attempt))

    def set_progress(self, job_id: str, progress: float) -> None:
        with self._transaction() as db:
            db.execute("UPDATE jobs SET progress=? WHERE id=? AND state='running'",
                       (min(max(float(progress), 0.0), 1.0), job_id))

    def finish(self, job_id: str, state: JobState, error: str | None = None,
               timings: dict[str, float] | None = None, error_kind: str | None = None,
               attempt: int | None = None) -> bool:
        """Move a queued or running job (of this ``attempt``, if given) to a terminal
        state; False if it already was terminal (or the attempt is not current)."""
        with self._transaction() as db:
            cur = db.execute(
                "UPDATE jobs SET state=?, finished=?, error=?, error_kind=?, "
                "timings=COALESCE(?, timings), "
                "progress=CASE WHEN ?='done' THEN 1 ELSE progress END "
                "WHERE id=? AND state IN ('queued', 'running') AND (? IS NULL OR attempt=?)",
                (state, time.time(), error, error_kind,
                 None if timings is None else json.dumps(timings), state, job_id, attempt,
                 attempt))
            return cur.rowcount == 1

    def commit(self, job_id: str, attempt: int, timings: dict[str, float]) -> bool:
        """Publish the staging folder of ``attempt`` as the job's result and mark it done,
        only if the store says this attempt is running; else remove the staging folder.
        Returns whether it was published."""
        staging, final = self.staging_dir(job_id, attempt), self.result_dir(job_id)
        with self._transaction() as db:
            row = db.execute("SELECT state, attempt FROM jobs WHERE id=?", (job_id,)).fetchone()
            current = row is not None and row["state"] == "running" and row["attempt"] == attempt
            if current:
                if final.exists():
                    shutil.rmtree(final)
                os.replace(staging, final)
                db.execute("UPDATE jobs SET state='done', finished=?, progress=1, timings=? "
                           "WHERE id=?", (time.time(), json.dumps(timings), job_id))
        if not current:
            shutil.rmtree(staging, ignore_errors=True)
        return current

    def running_processes(self) -> list[dict[str, Any]]:
        """Recorded processes of ``running`` jobs: ``{"id", "pid", "pid_start"}``."""
        with self._connect() as db:
            rows = db.execute("SELECT id, pid, pid_start FROM jobs WHERE state='running' AND "
                              "pid IS NOT NULL").fetchall()
        return [dict(r) for r in rows]

    def recover(self) -> int:
        """After a restart (once leftover processes are killed): running jobs become
        failed, and every staging folder is removed. Returns how many jobs failed."""
        with self._transaction() as db:
            cur = db.execute("UPDATE jobs SET state='failed', finished=?, error=?, "
                             "error_kind='internal' WHERE state='running'",
                             (time.time(), "the server stopped while the job was running"))
            failed = cur.rowcount
        for staging in (self.data_dir / "jobs").glob(f"*/{STAGING_PREFIX}*"):
            shutil.rmtree(staging, ignore_errors=True)
        return failed

    def delete_job(self, job_id: str) -> bool:
        """Remove a finished job's row and files; False when it is queued or running."""
        with self._transaction() as db:
            cur = db.execute("DELETE FROM jobs WHERE id=? AND state IN ('done', 'failed', "
                             "'cancelled')", (job_id,))
            deleted = cur.rowcount == 1
        if deleted:
            shutil.rmtree(self.job_dir(job_id), ignore_errors=True)
        return deleted

    def counts(self) -> dict[str, int]:
        with self._connect() as db:
            rows = db.execute("SELECT state, COUNT(*) AS n FROM jobs GROUP BY state").fetchall()
        return {r["state"]: r["n"] for r in rows}

    # ------------------------------------------------------------------ scenes
    def put_scene(self, scene_id: str, name: str, source: str, file: str | None,
                  summary: dict[str, Any], owner: str = "", size: int = 0,
                  max_scenes: int | None = None, max_bytes: int | None = None) -> None:
        """Store a scene (once per id) and, for uploads, the owner's reference to it.
        QuotaError (nothing stored) past the owner's ``max_scenes`` or ``max_bytes``."""
        now = time.time()
        with self._transaction() as db:
            if source == "upload":
                mine = db.execute("SELECT 1 FROM scene_owners WHERE scene_id=? AND owner=?",
                                  (scene_id, owner)).fetchone()
                if mine is None:
                    count, used = db.execute(
                        "SELECT COUNT(*), COALESCE(SUM(s.bytes), 0) FROM scene_owners o JOIN "
                        "scenes s ON s.id=o.scene_id WHERE o.owner=?", (owner,)).fetchone()
                    if max_scenes is not None and count + 1 > max_scenes:
                        raise QuotaError(f"this key stores {count} scenes, its quota "
                                         f"(RAYPATH_MAX_SCENES); delete one first")
                    if max_bytes is not None and used + size > max_bytes:
                        raise QuotaError(f"this key stores {used:,} bytes of scenes; "
                                         f"{size:,} more exceed its quota of {max_bytes:,} "
                                         f"(RAYPATH_MAX_SCENE_BYTES); delete one first")
                    db.execute("INSERT INTO scene_owners (scene_id, owner) VALUES (?, ?)",
                               (scene_id, owner))
            db.execute("INSERT OR IGNORE INTO scenes (id, name, source, file, summary, created, "
                       "bytes, last_used) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                       (scene_id, name, source, file, json.dumps(summary), now, size, now))
            db.execute("UPDATE scenes SET last_used=? WHERE id=?", (now, scene_id))

    def list_scenes(self, owner: str = "") -> list[dict[str, Any]]:
        """Public (named) scenes and the owner's uploads."""
        with self._connect() as db:
            rows = db.execute(
                "SELECT id, name, source FROM scenes WHERE source != 'upload' OR id IN "
                "(SELECT scene_id FROM scene_owners WHERE owner=?) ORDER BY created",
                (owner,)).fetchall()
        return [{"id": r["id"], "name": r["name"], "source": r["source"]} for r in rows]

    def get_scene(self, scene_id: str, owner: str | None = None) -> dict[str, Any] | None:
        """A scene by id (for ``owner``: a public one or one of its uploads)."""
        with self._connect() as db:
            row = db.execute("SELECT * FROM scenes WHERE id=?", (scene_id,)).fetchone()
            if row is not None and owner is not None and row["source"] == "upload":
                if db.execute("SELECT 1 FROM scene_owners WHERE scene_id=? AND owner=?",
                              (scene_id, owner)).fetchone() is None:
                    row = None
        return None if row is None else _scene(row)

    def named_scene(self, source: str) -> dict[str, Any] | None:
        """The newest scene registered from a shipped or Sionna name."""
        with self._connect() as db:
            row = db.execute("SELECT * FROM scenes WHERE source=? ORDER BY created DESC "
                             "LIMIT 1", (source,)).fetchone()
        return None if row is None else _scene(row)

    def release_scene(self, scene_id: str, owner: str) -> bool:
        """Drop the owner's reference to an uploaded scene (the file goes with the sweep
        once nothing refers to it). False if the owner had none."""
        with self._transaction() as db:
            cur = db.execute("DELETE FROM scene_owners WHERE scene_id=? AND owner=?",
                             (scene_id, owner))
            return cur.rowcount == 1

    # --------------------------------------------------------------- retention
    def sweep(self, cutoff: float) -> dict[str, int]:
        """Remove finished jobs that ended before ``cutoff`` (Unix time) with their files,
        and scenes unused since ``cutoff`` or without owners that no queued or running
        job refers to. Never touches an active job or its scene."""
        with self._transaction() as db:
            old = [r["id"] for r in db.execute(
                "SELECT id FROM jobs WHERE state IN ('done', 'failed', 'cancelled') AND "
                "finished < ?", (cutoff,)).fetchall()]
            db.executemany("DELETE FROM jobs WHERE id=?", [(j,) for j in old])
            db.execute("DELETE FROM scene_owners WHERE scene_id IN (SELECT id FROM scenes "
                       "WHERE last_used < ?)", (cutoff,))
            gone = db.execute(
                "SELECT id, file, source FROM scenes WHERE (last_used < ? OR (source='upload' AND id "
                "NOT IN (SELECT scene_id FROM scene_owners))) AND id NOT IN (SELECT scene_id "
                "FROM jobs WHERE state IN ('queued', 'running') AND scene_id IS NOT NULL)",
                (cutoff,)).fetchall()
            db.executemany("DELETE FROM scenes WHERE id=?", [(r["id"],) for r in gone])
            db.executemany("DELETE FROM scene_owners WHERE scene_id=?", [(r["id"],) for r in gone])
        for job_id in old:
            shutil.rmtree(self.job_dir(job_id), ignore_errors=True)
        for row in gone:
            for path in scene_files(self.data_dir, row["id"], row["file"], row["source"]):
                path.unlink(missing_ok=True)
        return {"jobs": len(old), "scenes": len(gone)}


def scene_files(data_dir: Path, scene_id: str, file: str | None, source: str) -> list[Path]:
    """The files the store keeps for a scene: its footprint and, for an upload, the file
    (never a package file of a named scene)."""
    folder = Path(data_dir) / "scenes"
    out = [folder / f"{scene_id}.footprint.json"]
    if source == "upload" and file and Path(file).parent == folder:
        out.append(Path(file))
    return out


def _job(row: sqlite3.Row) -> dict[str, Any]:
    return {"id": row["id"], "kind": row["kind"], "state": row["state"],
            "progress": row["progress"], "created": row["created"], "started": row["started"],
            "finished": row["finished"], "error": row["error"], "error_kind": row["error_kind"],
            "timings": json.loads(row["timings"]) if row["timings"] else None,
            "request": json.loads(row["request"]), "owner": row["owner"],
            "scene_id": row["scene_id"], "attempt": row["attempt"]}


def _scene(row: sqlite3.Row) -> dict[str, Any]:
    return {"id": row["id"], "name": row["name"], "source": row["source"], "file": row["file"],
            "summary": json.loads(row["summary"]), "bytes": row["bytes"]}
