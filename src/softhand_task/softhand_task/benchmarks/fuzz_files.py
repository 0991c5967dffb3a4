"""File cases of the hostile-input suite: the grasp database CLI on every kind of bad database file.

Each kind of file (missing, empty, a directory, random bytes, text, another application's SQLite
database, one marked as ours but without our tables, a real one truncated, one with a damaged page,
a newer schema, and two good controls: a copy of the demo's database and the same in a read-only
folder) meets every read command of ``grasp_db`` (stats, export, check) and ``prune``, the one that
writes. A case passes when the command either answers (the good files) or refuses in one line with
exit 2 or 3 (a stale database), with no traceback; *data lost* counts files whose bytes a command
changed, other than prune's own deletions on a good file (checked by its rows instead).
"""

from __future__ import annotations

import hashlib
import pathlib
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time

COMMANDS = (('stats',), ('export', '--format', 'csv', '--out', '-'), ('check', '--set', 'demo'), ('prune',))
CLI_TIMEOUT = 300.0   # s: a hung command, not a duration (the demo database's check plans its candidates)


def _digest(path: pathlib.Path) -> str | None:
    if not path.is_file():
        return None
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _rows(path: pathlib.Path) -> list:
    con = sqlite3.connect(f'file:{path}?mode=ro', uri=True)
    try:
        return con.execute('SELECT * FROM trials ORDER BY id').fetchall()
    finally:
        con.close()


def make_files(folder: pathlib.Path, good: pathlib.Path) -> dict:
    """{kind: path} of the hostile files (and the good controls) in ``folder``."""
    files = {'missing': folder / 'missing.sqlite', 'directory': folder / 'directory.sqlite'}
    files['directory'].mkdir()
    for kind, data in (('empty', b''), ('random bytes', bytes(range(256)) * 64),
                       ('text', b'object_id,success\nbook,1\n' * 100)):
        files[kind] = folder / f'{kind.replace(" ", "_")}.sqlite'
        files[kind].write_bytes(data)
    files['foreign sqlite'] = folder / 'foreign.sqlite'
    con = sqlite3.connect(files['foreign sqlite'])
    con.execute('CREATE TABLE notes (text TEXT)')
    con.commit()
    con.close()
    files['forged marker'] = folder / 'forged.sqlite'
    con = sqlite3.connect(files['forged marker'])
    con.execute('PRAGMA application_id = 1397245764')   # ours, without our tables
    con.execute('CREATE TABLE meta (key TEXT)')
    con.commit()
    con.close()
    data = good.read_bytes()
    files['truncated'] = folder / 'truncated.sqlite'
    files['truncated'].write_bytes(data[:len(data) // 2])
    files['damaged page'] = folder / 'damaged.sqlite'
    bad = bytearray(data)
    bad[len(bad) // 2:len(bad) // 2 + 4096] = b'\xff' * 4096
    files['damaged page'].write_bytes(bytes(bad))
    files['newer schema'] = folder / 'newer.sqlite'
    shutil.copy(good, files['newer schema'])
    con = sqlite3.connect(files['newer schema'])
    con.execute('PRAGMA user_version = 99')
    con.commit()
    con.close()
    files['good copy'] = folder / 'good.sqlite'
    shutil.copy(good, files['good copy'])
    readonly = folder / 'readonly'
    readonly.mkdir()
    files['good, read-only folder'] = readonly / 'good.sqlite'
    shutil.copy(good, files['good, read-only folder'])
    readonly.chmod(0o555)
    return files


def run_case(kind: str, path: pathlib.Path, command: tuple) -> dict:
    before = _digest(path)
    rows = _rows(path) if kind.startswith('good') else None
    cmd = [sys.executable, '-m', 'softhand_planner.database.cli', *command, '--db', str(path)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=CLI_TIMEOUT, stdin=subprocess.DEVNULL)
        status, err = p.returncode, p.stderr
    except subprocess.TimeoutExpired:
        status, err = None, 'no answer'
    case = {'file': kind, 'command': command[0], 'status': status}
    if status is None:
        case['verdict'] = 'hang'
    elif 'Traceback' in err or status not in (0, 2, 3):
        case['verdict'], case['detail'] = 'crash', err.strip().splitlines()[-1:] or ['']
    elif status == 0 and not kind.startswith('good'):
        case['verdict'] = 'accepted'
    elif status != 0 and kind.startswith('good') and not (command[0] == 'prune' and 'read-only' in kind):
        case['verdict'], case['detail'] = 'refused a good file', err.strip().splitlines()[-1:]
    else:
        case['verdict'] = 'ok'
    if rows is not None:
        lost = _rows(path) != rows and command[0] != 'prune'
    else:
        lost = _digest(path) != before
    case['data_lost'] = bool(lost)
    return case


def fuzz_files(good: pathlib.Path, quick: bool = False) -> dict:
    """Every file kind against every command (quick: stats and prune only)."""
    t0 = time.monotonic()
    commands = [c for c in COMMANDS if not quick or c[0] in ('stats', 'prune')]
    folder = pathlib.Path(tempfile.mkdtemp(prefix='fuzz-files-'))
    try:
        files = make_files(folder, good)
        cases = [run_case(kind, path, command) for kind, path in files.items() for command in commands]
    finally:
        (folder / 'readonly').chmod(0o755)
        shutil.rmtree(folder)
    bad = [c for c in cases if c['verdict'] != 'ok' or c['data_lost']]
    return {'file_cases': len(cases), 'file_crashes': sum(c['verdict'] == 'crash' for c in cases),
            'file_hangs': sum(c['verdict'] == 'hang' for c in cases),
            'file_accepts': sum(c['verdict'] == 'accepted' for c in cases),
            'data_lost': sum(c['data_lost'] for c in cases), 'file_failures': bad,
            'file_seconds': round(time.monotonic() - t0, 1)}
