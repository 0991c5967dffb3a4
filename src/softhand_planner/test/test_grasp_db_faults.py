"""The grasp database under faults: a builder killed mid-build and a full disk (a file-size limit,
RLIMIT_FSIZE, stands in for one) lose no row and half-write none; the next build resumes."""

import os
import resource
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

OBJECTS = ['soap_bar', 'foam_brick']
CANDIDATES = 4
REQUIRED = ('object_id', 'candidate_index', 'success', 'quality', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw')
BUILD_TIMEOUT = 600.0   # s: a dead builder, not a duration

pytestmark = pytest.mark.slow


def _build_command(db):
    return [sys.executable, '-m', 'softhand_planner.database.cli', 'build', '--db', str(db), '--objects',
            *OBJECTS, '--max-candidates', str(CANDIDATES), '--workers', '0', '--no-progress', '--no-shake']


def _rows(db) -> dict:
    """(object, candidate) -> every stored column of the current rows, after an integrity check."""
    con = sqlite3.connect(f'file:{db}?mode=ro', uri=True)
    try:
        assert con.execute('PRAGMA integrity_check').fetchone() == ('ok',)
        cols = [c[1] for c in con.execute('PRAGMA table_info(trials)')]
        rows = {}
        for r in con.execute('SELECT * FROM trials'):
            rec = dict(zip(cols, r))
            rows[(rec['object_id'], rec['candidate_index'])] = rec
        return rows
    finally:
        con.close()


def _complete(rows: dict) -> bool:
    return all(rec[c] is not None for rec in rows.values() for c in REQUIRED)


def _resume_keeps(db, before: dict) -> None:
    """A build without the fault finishes the set and leaves the rows stored before it as they were."""
    done = subprocess.run(_build_command(db), capture_output=True, text=True, timeout=BUILD_TIMEOUT)
    assert done.returncode == 0, done.stderr
    after = _rows(db)
    assert len(after) == len(OBJECTS) * CANDIDATES and _complete(after)
    assert all(after[k] == rec for k, rec in before.items())


def test_a_full_disk_stops_the_build_in_one_line_and_loses_nothing(tmp_path):
    db = tmp_path / 'g.sqlite'

    def limit():   # writes past 150 kB fail with EFBIG instead of killing the process
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (150_000, 150_000))
    full = subprocess.run(_build_command(db), capture_output=True, text=True, timeout=BUILD_TIMEOUT,
                          preexec_fn=limit)
    assert full.returncode == 2, full.stderr
    assert 'Traceback' not in full.stderr
    lines = [ln for ln in full.stderr.splitlines() if ln.strip() and 'pybullet build time' not in ln]
    assert len(lines) == 1 and 'cannot write' in lines[0] and 'disk full' in lines[0], lines
    before = _rows(db)
    assert 0 < len(before) < len(OBJECTS) * CANDIDATES and _complete(before)
    _resume_keeps(db, before)


def test_a_killed_builder_leaves_whole_rows_and_the_next_build_resumes(tmp_path):
    db = tmp_path / 'g.sqlite'
    proc = subprocess.Popen(_build_command(db), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + BUILD_TIMEOUT
        while time.monotonic() < deadline and proc.poll() is None:
            if db.exists():
                try:
                    if _rows(db):
                        break
                except (sqlite3.Error, AssertionError):
                    pass   # not initialised yet
            time.sleep(0.05)
        assert proc.poll() is None, 'the build ended before it could be killed'
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    before = _rows(db)
    assert 0 < len(before) < len(OBJECTS) * CANDIDATES and _complete(before)
    _resume_keeps(db, before)
