"""The grasp database: every simulated grasp trial, successes and failures, in one SQLite file.

Pure Python (sqlite3 + numpy), no rclpy, no pybullet. The paper's offline phase (Sect. 7.2, Fig. 12)
writes it, the scene filter and the planner node read it.

A row of ``trials`` is one candidate simulated once. It is keyed by its *provenance*, the tuple
(object id, mesh hash, hand id, hand params hash, code version, trial config hash), plus the candidate
index and a digest of the candidate pose (pose of the grasp frame H in the object frame, x y z qx qy qz qw,
the layout of ``Pose.as_list``). A UNIQUE constraint on that key makes a re-run skip finished trials
(resume) and makes concurrent writers harmless (``INSERT OR IGNORE``). Every write is one short
transaction in WAL mode, so a process killed at any moment leaves whole rows or none.

Stale rows: a changed mesh, hand, trial code or trial configuration gives a new provenance; its rows are
never mixed with the old ones because every query names one provenance. ``current`` remembers, per
(object, hand, physics engine), the provenance of the latest build; rows of any other provenance are
*stale* (``stale_count``, ``prune_stale``). One file holds the labels of several engines side by side
(the engine is part of the trial configuration); a handle reads one engine's (``engine``), and a grasp
another engine's trial of the same candidate dropped is *disputed* and ranked below the others.

Schema version 2 added the engine to ``current``; a version 1 file is upgraded when opened for writing
and read as it is (every row of pybullet, or of the engine its configuration names) when opened
read-only.

Refusal: a file that is not SQLite, is damaged, or is a SQLite database of another application (its
``application_id`` differs, or it holds tables but no softhand marker) raises :class:`GraspDBError` with
a message saying what was found. An empty file or a missing one is initialised.

Default location: ``$SOFTHAND_GRASP_DB`` if set, else ``$XDG_DATA_HOME/softhand/grasps.sqlite``, else
``~/.local/share/softhand/grasps.sqlite`` (:func:`default_db_path`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pathlib
import sqlite3
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from softhand_sim.poses import Pose

APPLICATION_ID = 0x53484744   # 'SHGD': marks a softhand grasp database (PRAGMA application_id)
SCHEMA_VERSION = 2            # PRAGMA user_version
SQLITE_HEADER = b'SQLite format 3\x00'
BUSY_TIMEOUT_MS = 30000       # a second builder waits this long for the write lock

POSE_COLUMNS = ('x', 'y', 'z', 'qx', 'qy', 'qz', 'qw')
# Measurements of a trial (TrialResult fields) stored in their own columns; any other field goes to
# the JSON column ``extra``.
MEASUREMENTS = ('object_rise', 'lift_margin', 'slip', 'shake_survived', 'contact_count',
                'peak_penetration', 'sim_time', 'wall_time')
# Columns that depend on the machine, not on the simulation: left out of comparisons and digests.
NONDETERMINISTIC = ('id', 'wall_time')

# Quality score (interfaces_doc/grasp_quality.md): weights and reference scales.
Q_W_MARGIN, Q_W_SLIP, Q_W_SHAKE = 0.5, 0.3, 0.2
Q_MARGIN_REF = 0.10    # m: the margin of an object that followed the hand exactly (the 0.1 m threshold)
Q_SLIP_REF = 0.05      # m: this much slip of the object relative to the hand scores zero
Q_SHAKE_UNKNOWN = 0.5  # shake term when the trial did not shake

_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE trials (
    id INTEGER PRIMARY KEY,
    object_id TEXT NOT NULL,
    mesh_hash TEXT NOT NULL,
    hand_id TEXT NOT NULL,
    hand_hash TEXT NOT NULL,
    code_version TEXT NOT NULL,
    config_hash TEXT NOT NULL,
    candidate_index INTEGER NOT NULL,
    pose_key TEXT NOT NULL,
    box_index INTEGER,
    candidate_score REAL,
    x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
    qx REAL NOT NULL, qy REAL NOT NULL, qz REAL NOT NULL, qw REAL NOT NULL,
    seed INTEGER NOT NULL,
    success INTEGER NOT NULL CHECK (success IN (0, 1)),
    object_rise REAL, lift_margin REAL, slip REAL, shake_survived INTEGER, contact_count INTEGER,
    peak_penetration REAL, sim_time REAL, wall_time REAL,
    reason TEXT NOT NULL DEFAULT '',
    quality REAL NOT NULL,
    extra TEXT NOT NULL DEFAULT '{}',
    UNIQUE (object_id, mesh_hash, hand_id, hand_hash, code_version, config_hash, candidate_index, pose_key)
);
CREATE INDEX trials_by_object ON trials (object_id, hand_id, success, quality);
CREATE TABLE current (
    object_id TEXT NOT NULL,
    hand_id TEXT NOT NULL,
    mesh_hash TEXT NOT NULL,
    hand_hash TEXT NOT NULL,
    code_version TEXT NOT NULL,
    config_hash TEXT NOT NULL,
    config TEXT NOT NULL,
    candidates INTEGER NOT NULL,
    engine TEXT NOT NULL DEFAULT 'pybullet',
    PRIMARY KEY (object_id, hand_id, engine)
);
CREATE TABLE builds (
    id INTEGER PRIMARY KEY,
    started REAL NOT NULL,
    finished REAL,
    hand_id TEXT NOT NULL,
    objects TEXT NOT NULL,
    config TEXT NOT NULL,
    code_version TEXT NOT NULL,
    engine TEXT NOT NULL,
    trials_run INTEGER NOT NULL DEFAULT 0,
    status TEXT NOT NULL DEFAULT 'running'
);
"""


class GraspDBError(RuntimeError):
    """A database file that cannot be used: not SQLite, damaged, foreign, too new, or missing."""


def _sqlite_failure(path, exc: sqlite3.Error) -> GraspDBError:
    """The one-line reason for a failed SQLite call: a full disk, a write refused or an I/O error is not
    damage (the file is intact: a transaction is whole or absent), and says so."""
    name = getattr(exc, 'sqlite_errorname', '') or ''
    if name == 'SQLITE_FULL' or name.startswith('SQLITE_IOERR'):
        return GraspDBError(f'{path}: cannot write ({exc}): is the disk full, or a file size limit '
                            f'reached? Nothing half-written is kept: a re-run resumes')
    if name.startswith(('SQLITE_READONLY', 'SQLITE_CANTOPEN', 'SQLITE_PERM')):
        return GraspDBError(f'{path}: cannot write or open it ({exc}): check the folder\'s permissions')
    return GraspDBError(f'{path} is damaged or not a grasp database: {exc}')


class UnknownObjectError(KeyError):
    """An object (or object and hand) the database holds no trials for."""

    def __str__(self) -> str:  # KeyError quotes its argument; keep the message readable
        return str(self.args[0]) if self.args else ''


def user_data_dir() -> pathlib.Path:
    """The user's softhand data folder: $XDG_DATA_HOME/softhand, else ~/.local/share/softhand."""
    xdg = os.environ.get('XDG_DATA_HOME')
    base = pathlib.Path(xdg) if xdg else pathlib.Path.home() / '.local' / 'share'
    return base / 'softhand'


def default_db_path() -> pathlib.Path:
    """$SOFTHAND_GRASP_DB, else $XDG_DATA_HOME/softhand/grasps.sqlite, else ~/.local/share/softhand/..."""
    env = os.environ.get('SOFTHAND_GRASP_DB')
    if env:
        return pathlib.Path(env).expanduser()
    return user_data_dir() / 'grasps.sqlite'


def config_hash(config: dict) -> str:
    """Digest of a trial configuration (seed, shake, lift settings...): canonical JSON, sha256[:16]."""
    text = json.dumps(config, sort_keys=True, separators=(',', ':'), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def pose_key(pose_list) -> str:
    """Digest of a candidate pose rounded to 1e-7 m / 1e-7 (a pose changed by more is a new trial)."""
    vals = [float(v) for v in pose_list]
    if len(vals) != 7 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f'a candidate pose is 7 finite numbers (x y z qx qy qz qw), got {pose_list!r}')
    text = ','.join(f'{round(v, 7) + 0.0:.7f}' for v in vals)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def quality_score(success: bool, lift_margin=None, slip=None, shake_survived=None) -> float:
    """The ranking score in [0, 1] (interfaces_doc/grasp_quality.md). 0 for a failed trial; otherwise
    Q_W_MARGIN * clip(lift_margin / Q_MARGIN_REF) + Q_W_SLIP * (1 - clip(slip / Q_SLIP_REF))
    + Q_W_SHAKE * shake term (1 survived, 0 dropped, Q_SHAKE_UNKNOWN not shaken). A missing or
    non-finite measurement counts as its worst value."""
    if not success:
        return 0.0

    def clip01(v):
        return min(1.0, max(0.0, v))

    def finite(v):
        return v is not None and math.isfinite(float(v))

    margin = clip01(float(lift_margin) / Q_MARGIN_REF) if finite(lift_margin) else 0.0
    slip_term = 1.0 - clip01(abs(float(slip)) / Q_SLIP_REF) if finite(slip) else 0.0
    shake = Q_SHAKE_UNKNOWN if shake_survived is None else (1.0 if shake_survived else 0.0)
    return round(Q_W_MARGIN * margin + Q_W_SLIP * slip_term + Q_W_SHAKE * shake, 9)


@dataclass(frozen=True)
class Provenance:
    """What a trial's outcome depends on; rows of different provenance are never mixed."""

    object_id: str
    mesh_hash: str
    hand_id: str
    hand_hash: str
    code_version: str
    config_hash: str
    engine: str = 'pybullet'    # also inside config_hash: not part of the key

    def key(self) -> tuple:
        return (self.object_id, self.mesh_hash, self.hand_id, self.hand_hash, self.code_version,
                self.config_hash)


_PROV_WHERE = ('object_id = ? AND mesh_hash = ? AND hand_id = ? AND hand_hash = ? AND code_version = ? '
               'AND config_hash = ?')

# The current provenances with their engine, whatever the file's schema version (a temporary view).
_CURRENT = 'current_engines'
_CURRENT_VIEWS = {
    1: "SELECT *, coalesce(json_extract(config, '$.engine'), 'pybullet') AS engine FROM main.current",
    2: 'SELECT * FROM main.current'}
# rows of trials t whose provenance is the current one of their (object, hand, engine)
_JOIN_CURRENT = (f' JOIN {_CURRENT} c ON c.object_id = t.object_id AND c.hand_id = t.hand_id AND '
                 'c.mesh_hash = t.mesh_hash AND c.hand_hash = t.hand_hash AND '
                 'c.code_version = t.code_version AND c.config_hash = t.config_hash')
# whether another engine's current trial of the same candidate (of the same mesh and hand) dropped it
_DISPUTED = (f'EXISTS (SELECT 1 FROM {_CURRENT} oc JOIN trials o ON o.object_id = oc.object_id AND '
             'o.hand_id = oc.hand_id AND o.mesh_hash = oc.mesh_hash AND o.hand_hash = oc.hand_hash AND '
             'o.code_version = oc.code_version AND o.config_hash = oc.config_hash '
             'WHERE oc.engine != ? AND oc.object_id = t.object_id AND oc.hand_id = t.hand_id AND '
             'oc.mesh_hash = t.mesh_hash AND oc.hand_hash = t.hand_hash AND '
             'o.candidate_index = t.candidate_index AND o.pose_key = t.pose_key AND o.success = 0)')


@dataclass(frozen=True)
class StoredGrasp:
    """One row of the database as the scene filter sees it."""

    object_id: str
    candidate_index: int
    pose: Pose              # grasp frame H in the object frame
    success: bool
    quality: float
    box_index: int | None = None
    lift_margin: float | None = None
    slip: float | None = None
    shake_survived: bool | None = None
    closed_q: dict | None = None   # {joint: rad} of the hand closed on the object in its trial, or None
    disputed: bool = False         # another engine's trial of the same candidate did not hold


def _check_header(path: pathlib.Path) -> None:
    try:
        with open(path, 'rb') as f:
            head = f.read(len(SQLITE_HEADER))
    except OSError as exc:
        raise GraspDBError(f'cannot read grasp database {path}: {exc}') from exc
    if head and head != SQLITE_HEADER:
        raise GraspDBError(f'{path} is not a SQLite database (it starts with {head[:16]!r}); '
                           'refusing to use it as a grasp database')


class GraspDB:
    """A softhand grasp database file (see the module docstring). Use as a context manager or call
    close(). ``readonly=True`` never creates or changes the file. ``check=True`` runs SQLite's
    quick_check on open (detects damage at the cost of one read of the file). ``engine``: whose labels
    ``current``, ``grasps`` and ``objects`` read (a file may hold several engines')."""

    def __init__(self, path=None, *, readonly: bool = False, check: bool = True, engine: str = 'pybullet'):
        self.path = pathlib.Path(path).expanduser() if path is not None else default_db_path()
        self.readonly, self.engine = readonly, engine
        exists = self.path.exists() and self.path.stat().st_size > 0
        if self.path.exists() and self.path.is_dir():
            raise GraspDBError(f'{self.path} is a directory, not a grasp database file')
        if exists:
            _check_header(self.path)
        elif readonly:
            raise GraspDBError(f'no grasp database at {self.path}; build one with `grasp_db build`')
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            if readonly:
                self._con = self._connect_readonly()
            else:
                self._con = sqlite3.connect(str(self.path), timeout=BUSY_TIMEOUT_MS / 1e3,
                                            isolation_level=None)
            self._con.execute(f'PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}')
            self._open(check)
        except sqlite3.DatabaseError as exc:
            self._close_quietly()
            raise _sqlite_failure(self.path, exc) from exc
        except GraspDBError:
            self._close_quietly()
            raise

    # -- opening -------------------------------------------------------------------------------------
    def _connect_readonly(self) -> sqlite3.Connection:
        """A read-only connection. A WAL database's reader makes a -shm index beside the file; in a
        folder it cannot write, the file is opened immutable instead, which is exact when no
        write-ahead log with changes lies beside it (a closed database has folded its log in)."""
        def connect(extra=''):
            return sqlite3.connect(f'file:{self.path}?mode=ro{extra}', uri=True,
                                   timeout=BUSY_TIMEOUT_MS / 1e3, isolation_level=None)
        con = connect()
        try:
            con.execute('PRAGMA schema_version').fetchone()     # the first read opens the WAL index
            return con
        except sqlite3.OperationalError as exc:
            con.close()
            if os.access(self.path.parent, os.W_OK) or \
                    not (getattr(exc, 'sqlite_errorname', '') or '').startswith(('SQLITE_CANTOPEN',
                                                                                 'SQLITE_READONLY')):
                raise
        wal = self.path.with_name(self.path.name + '-wal')
        if wal.exists() and wal.stat().st_size > 0:
            raise GraspDBError(f'{self.path}: its write-ahead log {wal.name} holds changes not yet in the '
                               'file, and a reader cannot apply them in this read-only folder; open it '
                               'once where its folder can be written (that folds the log in), or copy '
                               'both files elsewhere')
        return connect('&immutable=1')

    def _open(self, check: bool) -> None:
        con = self._con
        con.execute('BEGIN')   # one snapshot: a second builder may be initialising the file
        try:
            app_id = con.execute('PRAGMA application_id').fetchone()[0]
            tables = [r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
        finally:
            con.execute('COMMIT')
        if app_id == 0 and not tables:
            if self.readonly:
                raise GraspDBError(f'{self.path} is an empty database; build one with `grasp_db build`')
            self._initialise()
            self._view_current(SCHEMA_VERSION)
            return
        if app_id != APPLICATION_ID:
            raise GraspDBError(
                f'{self.path} is a SQLite database of another application (application_id {app_id:#x}, '
                f'tables: {", ".join(sorted(tables)) or "none"}); refusing to use it as a grasp database')
        version = con.execute('PRAGMA user_version').fetchone()[0]
        if version > SCHEMA_VERSION:
            raise GraspDBError(f'{self.path} has schema version {version}, newer than this softhand '
                               f'({SCHEMA_VERSION}); update softhand or use another file')
        missing = {'meta', 'trials', 'current', 'builds'} - set(tables)
        if missing:
            raise GraspDBError(f'{self.path} is marked as a grasp database but lacks the tables '
                               f'{sorted(missing)}: it is damaged')
        if check:
            res = [r[0] for r in con.execute('PRAGMA quick_check')]
            if res != ['ok']:
                raise GraspDBError(f'{self.path} is damaged (SQLite quick_check: {"; ".join(res[:3])})')
        if not self.readonly:
            self._use_wal()
            if version < SCHEMA_VERSION:
                self._upgrade(version)
                version = SCHEMA_VERSION
        self._view_current(version)

    def _view_current(self, version: int) -> None:
        self._con.execute(f'CREATE TEMP VIEW IF NOT EXISTS {_CURRENT} AS {_CURRENT_VIEWS[version]}')

    def _upgrade(self, version: int) -> None:
        """Schema 1 -> 2: the engine joins current's key (each row's from its configuration)."""
        def upgrade(con):
            if con.execute('PRAGMA user_version').fetchone()[0] >= SCHEMA_VERSION:
                return    # a second writer upgraded it while we waited for the lock
            table = _SCHEMA[_SCHEMA.index('CREATE TABLE current'):]
            table = table[:table.index(';')].replace('CREATE TABLE current', 'CREATE TABLE current_v2')
            con.execute(table)
            con.execute(f'INSERT INTO current_v2 {_CURRENT_VIEWS[1]}')
            con.execute('DROP TABLE current')
            con.execute('ALTER TABLE current_v2 RENAME TO current')
            con.execute(f'PRAGMA user_version = {SCHEMA_VERSION}')
            con.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION),))
        if version != 1:
            raise GraspDBError(f'{self.path}: no upgrade from schema version {version}')
        self._write(upgrade)

    def _use_wal(self) -> None:
        # Switching a new file to WAL needs its exclusive lock, and SQLite returns "locked" at once,
        # without the busy handler, when waiting could deadlock with a second builder's transaction:
        # retry while that peer is still making progress (its lock is held for one short write).
        deadline = time.monotonic() + BUSY_TIMEOUT_MS / 1e3
        while True:
            try:
                self._con.execute('PRAGMA journal_mode = WAL')
                break
            except sqlite3.OperationalError as exc:
                if 'locked' not in str(exc) or time.monotonic() > deadline:
                    raise
                time.sleep(0.01)
        self._con.execute('PRAGMA synchronous = NORMAL')

    def _initialise(self) -> None:
        con = self._con
        self._use_wal()
        con.execute('BEGIN IMMEDIATE')
        try:
            # a second builder may have initialised the file while we waited for the lock
            if con.execute("SELECT count(*) FROM sqlite_master WHERE type = 'table'").fetchone()[0]:
                con.execute('ROLLBACK')
                self._open(check=False)
                return
            con.execute(f'PRAGMA application_id = {APPLICATION_ID}')
            con.execute(f'PRAGMA user_version = {SCHEMA_VERSION}')
            for stmt in _SCHEMA.split(';'):
                if stmt.strip():
                    con.execute(stmt)
            con.execute("INSERT INTO meta VALUES ('format', 'softhand grasp database')")
            con.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
            con.execute('COMMIT')
        except BaseException:
            con.execute('ROLLBACK')
            raise

    def _close_quietly(self) -> None:
        con = getattr(self, '_con', None)
        if con is not None:
            try:
                con.close()
            except sqlite3.Error:
                pass
            self._con = None

    def close(self) -> None:
        self._close_quietly()

    def __enter__(self) -> GraspDB:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _write(self, fn):
        """Run fn(con) inside one IMMEDIATE transaction (whole or nothing)."""
        if self.readonly:
            raise GraspDBError(f'{self.path} is open read-only')
        con = self._con
        try:
            con.execute('BEGIN IMMEDIATE')
            try:
                out = fn(con)
                con.execute('COMMIT')
                return out
            except BaseException:
                if con.in_transaction:
                    con.execute('ROLLBACK')
                raise
        except sqlite3.OperationalError as exc:
            raise _sqlite_failure(self.path, exc) from exc

    # -- writing -------------------------------------------------------------------------------------
    def set_current(self, prov: Provenance, config: dict, candidates: int) -> None:
        """Record prov as the current provenance of (object, hand, its engine): older rows become
        stale."""
        self._write(lambda con: con.execute(
            'INSERT OR REPLACE INTO current (object_id, hand_id, mesh_hash, hand_hash, code_version, '
            'config_hash, config, candidates, engine) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)',
            (prov.object_id, prov.hand_id, prov.mesh_hash, prov.hand_hash, prov.code_version,
             prov.config_hash, json.dumps(config, sort_keys=True, default=str), int(candidates),
             prov.engine)))

    def add_trial(self, prov: Provenance, candidate_index: int, pose, result: dict, *, seed: int,
                  box_index=None, candidate_score=None) -> bool:
        """Store one trial (result: the TrialResult fields as a dict). Returns False when the same
        trial was already stored (by this or another builder): the first row is kept."""
        return self.add_trials([(prov, candidate_index, pose, result, seed, box_index, candidate_score)]) == 1

    def add_trials(self, rows) -> int:
        """Store several trials in one transaction; rows of (prov, candidate_index, pose, result, seed,
        box_index, candidate_score). Returns how many were new."""
        records = [self._record(*r) for r in rows]
        cols = list(records[0]) if records else []
        sql = (f'INSERT OR IGNORE INTO trials ({", ".join(cols)}) '
               f'VALUES ({", ".join("?" for _ in cols)})')

        def write(con):
            n = 0
            for rec in records:
                n += con.execute(sql, list(rec.values())).rowcount
            return n
        return self._write(write) if records else 0

    @staticmethod
    def _record(prov, candidate_index, pose, result, seed, box_index, candidate_score) -> dict:
        values = pose.as_list() if isinstance(pose, Pose) else [float(v) for v in pose]
        key = pose_key(values)
        res = dict(result)
        success = bool(res.pop('success'))
        rec = dict(zip(('object_id', 'mesh_hash', 'hand_id', 'hand_hash', 'code_version', 'config_hash'),
                       prov.key()))
        rec.update(candidate_index=int(candidate_index), pose_key=key,
                   box_index=None if box_index is None else int(box_index),
                   candidate_score=None if candidate_score is None else float(candidate_score))
        rec.update(zip(POSE_COLUMNS, values))
        rec.update(seed=int(seed), success=int(success))
        for m in MEASUREMENTS:
            v = res.pop(m, None)
            if m in ('shake_survived', 'contact_count'):
                rec[m] = None if v is None else int(v)
            else:
                rec[m] = None if v is None or not math.isfinite(float(v)) else float(v)
        rec['reason'] = str(res.pop('reason', '') or '')
        rec['quality'] = quality_score(success, rec['lift_margin'], rec['slip'], rec['shake_survived'])
        rec['extra'] = json.dumps(_jsonable(res), sort_keys=True)
        return rec

    def begin_build(self, hand_id: str, objects, config: dict, code_version: str, engine: str) -> int:
        return self._write(lambda con: con.execute(
            'INSERT INTO builds (started, hand_id, objects, config, code_version, engine) '
            'VALUES (?, ?, ?, ?, ?, ?)',
            (time.time(), hand_id, json.dumps(list(objects)), json.dumps(config, sort_keys=True, default=str),
             code_version, engine)).lastrowid)

    def end_build(self, build_id: int, trials_run: int, status: str = 'finished') -> None:
        self._write(lambda con: con.execute(
            'UPDATE builds SET finished = ?, trials_run = ?, status = ? WHERE id = ?',
            (time.time(), int(trials_run), status, int(build_id))))

    def prune_stale(self) -> int:
        """Delete every row whose provenance is not the current one of its (object, hand, engine), and
        give the freed pages back (VACUUM): a rebuilt database is shipped, and the space of its old
        rows would stay in the file."""
        n = self._write(lambda con: con.execute(
            'DELETE FROM trials WHERE id NOT IN (SELECT t.id FROM trials t' + _JOIN_CURRENT + ')').rowcount)
        if n:
            try:
                self._con.execute('VACUUM')
            except sqlite3.OperationalError as exc:
                raise _sqlite_failure(self.path, exc) from exc
        return n

    # -- reading -------------------------------------------------------------------------------------
    def finished(self, prov: Provenance) -> set:
        """(candidate_index, pose_key) of every trial already stored under prov (resume skips them)."""
        return set(self._con.execute(f'SELECT candidate_index, pose_key FROM trials WHERE {_PROV_WHERE}',
                                     prov.key()).fetchall())

    def current(self, object_id: str, hand_id: str, engine: str | None = None) -> Provenance:
        """The current provenance of (object, hand) on ``engine`` (default: this handle's)."""
        engine = engine or self.engine
        row = self._con.execute(f'SELECT mesh_hash, hand_hash, code_version, config_hash FROM {_CURRENT} '
                                'WHERE object_id = ? AND hand_id = ? AND engine = ?',
                                (object_id, hand_id, engine)).fetchone()
        if row is None:
            known = self.objects(hand_id, engine)
            others = self.engines(object_id, hand_id)
            raise UnknownObjectError(
                f'the grasp database {self.path} has no grasps of object {object_id!r} for hand {hand_id!r}'
                + (f' on {engine}' if engine != 'pybullet' or others else '')
                + (f' (it has them on {", ".join(others)})' if others else '')
                + (f'; it holds: {", ".join(known)}' if known else '; it holds no objects for this hand'))
        return Provenance(object_id, row[0], hand_id, row[1], row[2], row[3], engine)

    def stored_id(self, spec, hand_id: str, engine: str | None = None) -> str:
        """The id this database keeps an object's grasps under (spec: its ObjectSpec): a library
        object's own id (a scene's copy of one, 'ball_085#3': the library object's); a file's found by
        its content (the mesh hash), so a moved or renamed file is the object it was built as, and an
        edited file a new one (UnknownObjectError until built)."""
        from softhand_sim.world.user_objects import is_file_object

        if not is_file_object(spec):
            return spec.library_id   # a copy's grasps are its library object's
        engine = engine or self.engine
        ids = self.ids_of_mesh(spec.mesh_hash, hand_id, engine)
        if ids:
            return spec.id if spec.id in ids else ids[0]
        raise UnknownObjectError(
            f'the grasp database {self.path} has no grasps of {spec.source!r} for hand {hand_id!r} on '
            f'{engine}: no object of its content (mesh {spec.mesh_hash[:12]}) was built (an edited file is '
            f'a new object): grasp_db build --objects {spec.source}')

    def ids_of_mesh(self, mesh_hash: str, hand_id: str, engine: str) -> list:
        """The ids whose current grasps were built from a mesh of this content hash, sorted."""
        return [r[0] for r in self._con.execute(
            f'SELECT object_id FROM {_CURRENT} WHERE mesh_hash = ? AND hand_id = ? AND engine = ? '
            'ORDER BY object_id', (mesh_hash, hand_id, engine))]

    def resolve(self, object_id: str, hand_id: str) -> tuple:
        """(the id this database keeps object_id's grasps under, the file's ObjectSpec or None): a path
        (softhand_sim.world.user_objects.is_object_path) is read, checked and found by its content
        (stored_id); a library id is taken as it is."""
        from softhand_sim.world.user_objects import is_object_path, user_object

        if not is_object_path(object_id):
            return object_id, None
        spec = user_object(object_id)
        return self.stored_id(spec, hand_id), spec

    def current_config(self, object_id: str, hand_id: str, engine: str | None = None) -> dict:
        row = self._con.execute(f'SELECT config, candidates FROM {_CURRENT} WHERE object_id = ? AND '
                                'hand_id = ? AND engine = ?', (object_id, hand_id, engine or self.engine)
                                ).fetchone()
        if row is None:
            self.current(object_id, hand_id, engine)  # raises the clear error
        return {**json.loads(row[0]), 'candidates': row[1]}

    def objects(self, hand_id: str | None = None, engine: str | None = None) -> list:
        """Object ids with a current provenance (for one hand, or any; on one engine, or any)."""
        where, args = _where(hand_id=hand_id, engine=engine)
        return [r[0] for r in self._con.execute(f'SELECT DISTINCT object_id FROM {_CURRENT}{where} '
                                                'ORDER BY object_id', args)]

    def hands(self) -> list:
        return [r[0] for r in self._con.execute(f'SELECT DISTINCT hand_id FROM {_CURRENT} ORDER BY hand_id')]

    def engines(self, object_id: str | None = None, hand_id: str | None = None) -> list:
        """The engines with current labels (of an object and hand, or any)."""
        where, args = _where(object_id=object_id, hand_id=hand_id)
        return [r[0] for r in self._con.execute(f'SELECT DISTINCT engine FROM {_CURRENT}{where} '
                                                'ORDER BY engine', args)]

    def grasps(self, object_id: str, hand_id: str, *, mesh_hash: str | None = None,
               hand_hash: str | None = None, successful_only: bool = True, limit: int | None = None) -> list:
        """Stored grasps of the current provenance of (object, hand) on this handle's engine, best
        quality first (ties by candidate index), disputed ones (another engine's current trial of the
        same candidate did not hold) after the others. With mesh_hash / hand_hash given, a database
        built for another mesh or hand raises GraspDBError (stale) instead of answering."""
        prov = self.current(object_id, hand_id)
        for name, want, have in (('mesh', mesh_hash, prov.mesh_hash), ('hand', hand_hash, prov.hand_hash)):
            if want is not None and want != have:
                raise GraspDBError(
                    f'the grasps of {object_id!r} in {self.path} were built for another {name} '
                    f'(hash {have[:12]}, current {want[:12]}): stale; rebuild with `grasp_db build`')
        sql = (f'SELECT candidate_index, {", ".join(POSE_COLUMNS)}, success, quality, box_index, '
               f'lift_margin, slip, shake_survived, extra, {_DISPUTED} AS disputed FROM trials t '
               f'WHERE {_PROV_WHERE}' + (' AND success = 1' if successful_only else '')
               + ' ORDER BY disputed ASC, quality DESC, candidate_index ASC, pose_key ASC'
               + (f' LIMIT {int(limit)}' if limit is not None else ''))
        out = []
        for r in self._con.execute(sql, (prov.engine, *prov.key())):
            out.append(StoredGrasp(object_id, r[0], Pose(r[1:4], r[4:8]), bool(r[8]), r[9], r[10], r[11],
                                   r[12], None if r[13] is None else bool(r[13]), _closed_q(r[14]),
                                   bool(r[15])))
        return out

    def rows(self, object_id: str | None = None, hand_id: str | None = None, *,
             include_stale: bool = False, deterministic: bool = False, engine: str | None = None) -> list:
        """Rows as dicts ordered by their key: the current ones with their engine (of every engine, or
        of ``engine``), or with include_stale every row, without it. deterministic=True drops the
        machine-dependent columns (id, wall_time), so two builds of the same inputs compare equal."""
        where, args = _where(**{'t.object_id': object_id, 't.hand_id': hand_id,
                                'c.engine': None if include_stale else engine})
        join, cols = ('', 't.*') if include_stale else (_JOIN_CURRENT, 't.*, c.engine AS engine')
        sql = (f'SELECT {cols} FROM trials t{join}{where}'
               ' ORDER BY t.object_id, t.hand_id, t.mesh_hash, t.hand_hash, t.code_version, t.config_hash, '
               't.candidate_index, t.pose_key')
        cur = self._con.execute(sql, args)
        names = [d[0] for d in cur.description]
        out = []
        for r in cur:
            row = dict(zip(names, r))
            if deterministic:
                for k in NONDETERMINISTIC:
                    row.pop(k, None)
            out.append(row)
        return out

    def content_digest(self, object_id: str | None = None, hand_id: str | None = None) -> str:
        """sha256 of the deterministic content of the current rows (equal for equal builds)."""
        h = hashlib.sha256()
        for row in self.rows(object_id, hand_id, deterministic=True):
            h.update(json.dumps(row, sort_keys=True, default=float).encode())
        return h.hexdigest()

    def stats(self, hand_id: str | None = None, engine: str | None = None) -> list:
        """Per (object, hand, engine) of the current provenance: trials, successes, success rate, best
        quality, mean wall time per trial (of one hand, or all; of one engine, or all)."""
        where, args = _where(**{'t.hand_id': hand_id, 'c.engine': engine})
        sql = ('SELECT t.object_id, t.hand_id, c.engine, count(*), sum(t.success), max(t.quality), '
               'avg(t.wall_time) FROM trials t' + _JOIN_CURRENT + where
               + ' GROUP BY t.object_id, t.hand_id, c.engine ORDER BY t.object_id, t.hand_id, c.engine')
        out = []
        for obj, hand, eng, n, s, best, wall in self._con.execute(sql, args):
            out.append({'object_id': obj, 'hand_id': hand, 'engine': eng, 'trials': n,
                        'successes': int(s or 0), 'success_rate': (s or 0) / n if n else 0.0,
                        'best_quality': best or 0.0, 'mean_wall_time': wall})
        return out

    def stale_count(self) -> int:
        total = self._con.execute('SELECT count(*) FROM trials').fetchone()[0]
        fresh = self._con.execute(
            'SELECT count(*) FROM trials t' + _JOIN_CURRENT).fetchone()[0]
        return total - fresh

    def builds(self) -> list:
        cur = self._con.execute('SELECT * FROM builds ORDER BY id')
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r)) for r in cur]


@dataclass(frozen=True)
class ProvenanceReport:
    """Result of check_provenance: fresh when every expected (object, hand) is current and complete."""

    fresh: bool
    missing: tuple          # object ids with no rows for the hand
    stale: tuple            # (object id, what differs) pairs
    incomplete: tuple       # (object id, stored trials, expected candidates)

    def summary(self) -> str:
        if self.fresh:
            return 'fresh'
        parts = []
        if self.missing:
            parts.append('missing: ' + ', '.join(self.missing))
        if self.stale:
            parts.append('stale: ' + ', '.join(f'{o} ({w})' for o, w in self.stale))
        if self.incomplete:
            parts.append('incomplete: ' + ', '.join(f'{o} ({n}/{m})' for o, n, m in self.incomplete))
        return '; '.join(parts)

    def as_dict(self) -> dict:
        return asdict(self)


def check_provenance(db: GraspDB, expected) -> ProvenanceReport:
    """Compare a database with the provenance the current code would build: expected is an iterable of
    Provenance (the builder's ``expected_provenance`` computes it). A shipped database is usable when
    the report is fresh; otherwise rebuild it."""
    missing, stale, incomplete = [], [], []
    for prov in expected:
        try:
            have = db.current(prov.object_id, prov.hand_id, prov.engine)
        except UnknownObjectError:
            # a file moved or renamed since the build is the object its content was built as
            same = db.ids_of_mesh(prov.mesh_hash, prov.hand_id, prov.engine)
            if not same:
                missing.append(prov.object_id)
                continue
            prov = replace(prov, object_id=same[0])
            have = db.current(prov.object_id, prov.hand_id, prov.engine)
        diffs = [name for name in ('mesh_hash', 'hand_hash', 'code_version', 'config_hash')
                 if getattr(have, name) != getattr(prov, name)]
        if diffs:
            stale.append((prov.object_id, ', '.join(d.replace('_', ' ') for d in diffs)))
            continue
        want = db.current_config(prov.object_id, prov.hand_id, prov.engine)['candidates']
        n = len(db.finished(prov))
        if n < want:
            incomplete.append((prov.object_id, n, want))
    return ProvenanceReport(not (missing or stale or incomplete), tuple(missing), tuple(stale),
                            tuple(incomplete))


def _where(**columns) -> tuple:
    """(' WHERE a = ? AND b = ?', [values]) for the columns given a value (none: ('', []))."""
    given = [(c, v) for c, v in columns.items() if v is not None]
    return (' WHERE ' + ' AND '.join(f'{c} = ?' for c, _ in given) if given else '', [v for _, v in given])


def _closed_q(extra: str | None) -> dict | None:
    """The closed-hand configuration a trial stored in ``extra`` (TrialResult.closed_q), or None."""
    if not extra or '"closed_q"' not in extra:
        return None
    q = json.loads(extra).get('closed_q')
    if not isinstance(q, dict) or not q:
        return None
    return {str(k): float(v) for k, v in q.items() if v is not None}


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer, np.bool_)):
        return v.item()
    if v is None or isinstance(v, (str, int, bool)):
        return v
    return str(v)
