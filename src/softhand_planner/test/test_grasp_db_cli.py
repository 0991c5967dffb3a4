"""The grasp_db CLI: stats, export, check (provenance), prune, sheet, clear errors; and, slow, real
physics builds killed with SIGKILL, or stopped by a full disk, and resumed by the CLI."""

import csv
import io
import json
import os
import resource
import signal
import subprocess
import sys
import time

import pytest
from test_grasp_db_builder import DigestTrialFactory, grid_candidates  # noqa: I001 (test helper)

from softhand_planner.database.builder import TrialConfig, build, code_version
from softhand_planner.database.cli import main
from softhand_planner.database.grasp_db import GraspDB


def _fake_build(path, objects=('soap_bar', 'book'), code=None, n=4):
    return build(path, list(objects), config=TrialConfig('softhand', shake=True), workers=0, max_candidates=n,
                 factory=DigestTrialFactory(), candidates_fn=grid_candidates, code=code or code_version(),
                 progress=False)


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_stats_export_check_prune(tmp_path, capsys):
    db = tmp_path / 'g.sqlite'
    _fake_build(db)
    rc, out, _ = run(capsys, 'stats', '--db', str(db))
    assert rc == 0 and 'soap_bar' in out and 'book' in out and '8 trials' in out
    rc, out, _ = run(capsys, 'stats', '--db', str(db), '--json')
    stats = json.loads(out)
    assert {o['object_id'] for o in stats['objects']} == {'soap_bar', 'book'} and stats['stale_rows'] == 0
    rc, out, _ = run(capsys, 'export', '--db', str(db), '--format', 'csv')
    rows = list(csv.DictReader(io.StringIO(out)))
    assert rc == 0 and len(rows) == 8
    assert {'x', 'qw', 'success', 'quality', 'mesh_hash', 'code_version'} <= set(rows[0])
    out_json = tmp_path / 'soap.json'
    rc, _, _ = run(capsys, 'export', '--db', str(db), '--format', 'json', '--object', 'soap_bar', '--out',
                   str(out_json))
    assert rc == 0 and len(json.loads(out_json.read_text())) == 4
    # fresh for the same objects and code; stale once the code version differs; missing for others
    rc, out, _ = run(capsys, 'check', '--db', str(db), '--objects', 'soap_bar', 'book')
    assert rc == 0 and 'fresh' in out
    rc, out, _ = run(capsys, 'check', '--db', str(db), '--objects', 'soap_bar', 'mug')
    assert rc == 3 and 'missing: mug' in out
    _fake_build(db, objects=('soap_bar',), code='older-code')
    rc, out, _ = run(capsys, 'check', '--db', str(db), '--objects', 'soap_bar')
    assert rc == 3 and 'stale: soap_bar (code version)' in out
    rc, out, _ = run(capsys, 'prune', '--db', str(db))
    assert rc == 0 and out.startswith('4 stale rows deleted')


def test_clear_errors(tmp_path, capsys):
    bad = tmp_path / 'bad.sqlite'
    bad.write_bytes(b'\x00garbage' * 100)
    rc, _, err = run(capsys, 'stats', '--db', str(bad))
    assert rc == 2 and 'not a SQLite database' in err
    rc, _, err = run(capsys, 'stats', '--db', str(tmp_path / 'none.sqlite'))
    assert rc == 2 and 'no grasp database' in err
    db = tmp_path / 'g.sqlite'
    _fake_build(db)
    rc, _, err = run(capsys, 'export', '--db', str(db), '--object', 'drill')
    assert rc == 2 and "no grasps of object 'drill'" in err
    rc, _, err = run(capsys, 'build', '--db', str(db), '--objects', 'no_such_thing', '--no-progress')
    assert rc == 2 and "unknown object 'no_such_thing'" in err
    with GraspDB(db) as g:   # no success at all for one object -> a clear answer from sheet
        for r in g.rows('book'):
            assert r['object_id'] == 'book'
    empty = tmp_path / 'empty.sqlite'
    build(empty, ['book'], config=TrialConfig('softhand'), workers=0, max_candidates=2,
          factory=_NeverFactory(), candidates_fn=grid_candidates, progress=False)
    png = str(tmp_path / 'x.png')
    rc, _, err = run(capsys, 'sheet', '--db', str(empty), '--object', 'book', '--out', png)
    assert rc == 2 and 'no successful grasp' in err
    # an output that cannot be written is one line, not a traceback; the database is untouched
    before = db.read_bytes()
    for out in ('/proc/softhand_rows.csv', str(db / 'under_a_file.json')):
        rc, _, err = run(capsys, 'export', '--db', str(db), '--format', out.rsplit('.', 1)[1], '--out', out)
        assert rc == 2 and err.startswith('grasp_db export: cannot write') and out in err, err
    assert db.read_bytes() == before


class _NeverFactory:
    def __call__(self, config):
        return lambda spec: {'success': False, 'reason': 'dropped'}


@pytest.mark.slow
def test_real_build_killed_and_resumed_by_the_cli(tmp_path, capsys):
    """Real physics: a CLI build of one object SIGKILLed after its first stored trial, resumed; the table
    equals an uninterrupted build's; the contact sheet renders from the simulation."""
    killed, whole = tmp_path / 'killed.sqlite', tmp_path / 'whole.sqlite'
    args = ['--objects', 'mug', '--max-candidates', '3', '--workers', '1', '--no-progress', '--no-shake']
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    cmd = [sys.executable, '-m', 'softhand_planner.database.cli', 'build', '--db', str(killed), *args]
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        n = 0
        while time.monotonic() < deadline and proc.poll() is None and n < 1:
            time.sleep(0.2)
            try:
                with GraspDB(killed, readonly=True, check=False) as db:
                    n = len(db.rows(include_stale=True))
            except Exception:  # noqa: BLE001 - not created yet
                n = 0
        assert proc.poll() is None, 'the build finished before it could be killed'
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
    with GraspDB(killed) as db:
        assert 1 <= len(db.rows()) < 3
    assert main(['build', '--db', str(killed), *args]) == 0
    assert main(['build', '--db', str(whole), *args]) == 0
    with GraspDB(killed) as a, GraspDB(whole) as b:
        ra, rb = a.rows(deterministic=True), b.rows(deterministic=True)
    assert len(ra) == 3 and ra == rb
    png = tmp_path / 'sheet.png'
    assert main(['sheet', '--db', str(whole), '--object', 'mug', '--all', '--n', '2', '--size', '96',
                 '--out', str(png)]) == 0
    from PIL import Image
    img = Image.open(png)
    assert img.size[0] == 2 * 96
    lo, hi = img.convert('L').getextrema()
    assert hi - lo > 50   # a rendered picture, not a blank tile


@pytest.mark.slow
def test_a_full_disk_stops_a_real_build_in_one_line_and_loses_nothing(tmp_path, capsys):
    """A build whose writes fail past 150 kB (RLIMIT_FSIZE stands in for a full disk) exits 2 with one
    line, not a traceback, and not calling the file damaged; the rows it stored are whole; the next
    build completes the set and leaves them as they were."""
    db = tmp_path / 'full.sqlite'
    args = ['--objects', 'soap_bar', 'foam_brick', '--max-candidates', '4', '--workers', '0', '--no-progress',
            '--no-shake']
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))

    def full_disk():   # past the limit a write fails with EFBIG instead of killing the process
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (150_000, 150_000))
    cmd = [sys.executable, '-m', 'softhand_planner.database.cli', 'build', '--db', str(db), *args]
    full = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600, preexec_fn=full_disk)
    lines = [ln for ln in full.stderr.splitlines() if ln.strip() and 'pybullet build time' not in ln]
    assert full.returncode == 2 and 'Traceback' not in full.stderr, full.stderr
    assert len(lines) == 1 and 'cannot write' in lines[0] and 'damaged' not in lines[0], lines
    with GraspDB(db) as g:   # opens with its quick_check: intact
        before = g.rows(deterministic=True)
    assert 1 <= len(before) < 8
    assert main(['build', '--db', str(db), *args]) == 0
    with GraspDB(db) as g:
        after = g.rows(deterministic=True)
    assert len(after) == 8 and all(r in after for r in before)


def test_two_engines_in_one_file_compared(tmp_path, capsys):
    db = tmp_path / 'g.sqlite'
    _fake_build(db)
    build(db, ['soap_bar', 'book'], config=TrialConfig('softhand', shake=True, engine='mujoco'), workers=0,
          max_candidates=4, factory=DigestTrialFactory(), candidates_fn=grid_candidates, progress=False)
    rc, out, _ = run(capsys, 'stats', '--db', str(db), '--json')
    assert sorted((s['object_id'], s['engine']) for s in json.loads(out)['objects']) == \
        [('book', 'mujoco'), ('book', 'pybullet'), ('soap_bar', 'mujoco'), ('soap_bar', 'pybullet')]
    for engine in ('pybullet', 'mujoco'):   # building one engine's labels kept the other's current
        rc, out, _ = run(capsys, 'check', '--db', str(db), '--objects', 'soap_bar', 'book',
                         '--engine', engine)
        assert rc == 0, out
    rc, out, _ = run(capsys, 'compare', '--db', str(db), '--json')
    result = json.loads(out)
    assert rc == 0 and result['compared'] == 8
    with GraspDB(db, readonly=True) as g:   # the same candidates' labels, read row by row
        labels = {e: {(r['object_id'], r['candidate_index']): r['success'] for r in g.rows(engine=e)}
                  for e in ('pybullet', 'mujoco')}
    assert result['agree'] == sum(labels['pybullet'][k] == labels['mujoco'][k] for k in labels['pybullet'])
    rc, out, _ = run(capsys, 'compare', '--db', str(db))
    assert rc == 0 and out.splitlines()[0].split() == ['object', 'compared', 'agree', 'agreement']
    assert any(line.startswith('all') for line in out.splitlines())
    rc, _, err = run(capsys, 'compare', '--db', str(db), '--engines', 'pybullet,pybullet')
    assert rc == 2 and 'two of' in err


@pytest.mark.parametrize('kind', ['missing', 'empty'])
def test_prune_refuses_a_file_that_is_no_database_and_makes_none(tmp_path, capsys, kind):
    db = tmp_path / 'g.sqlite'
    if kind == 'empty':
        db.write_bytes(b'')
    rc, _, err = run(capsys, 'prune', '--db', str(db))
    assert rc == 2 and 'no grasp database' in err and 'Traceback' not in err
    assert (db.exists() and db.stat().st_size == 0) if kind == 'empty' else not db.exists()


def test_a_users_file_is_found_by_its_content_moved_renamed_or_edited(tmp_path, capsys):
    """Built from one path, the object's grasps are found from a moved and renamed copy of the file
    (same content); an edited file is a new object, refused with the command that builds it."""
    import shutil

    import trimesh

    from softhand_planner.database.grasp_db import UnknownObjectError
    from softhand_sim.world.user_objects import user_object

    first = tmp_path / 'a' / 'tea_box.obj'
    first.parent.mkdir()
    trimesh.creation.box(extents=(0.06, 0.09, 0.2)).export(str(first))
    db = tmp_path / 'g.sqlite'
    _fake_build(db, objects=(str(first),))
    moved = tmp_path / 'b' / 'my_box.obj'
    moved.parent.mkdir()
    shutil.copy(first, moved)
    with GraspDB(db, readonly=True) as g:
        assert g.stored_id(user_object(str(moved)), 'softhand') == 'tea_box'
        assert g.resolve(str(moved), 'softhand')[0] == 'tea_box'
        assert g.resolve('soap_bar', 'softhand') == ('soap_bar', None)
    rc, out, err = run(capsys, 'export', '--db', str(db), '--object', str(moved), '--format', 'json')
    assert rc == 0 and json.loads(out) and all(r['object_id'] == 'tea_box' for r in json.loads(out))
    trimesh.creation.box(extents=(0.06, 0.09, 0.21)).export(str(moved))   # edited: a new object
    with GraspDB(db, readonly=True) as g, pytest.raises(UnknownObjectError, match='grasp_db build'):
        g.resolve(str(moved), 'softhand')
    rc, _, err = run(capsys, 'export', '--db', str(db), '--object', str(moved))
    assert rc == 2 and 'no object of its content' in err and len(err.strip().splitlines()) == 1
    mm = tmp_path / 'mm.obj'   # a 20 cm box written in millimetres
    trimesh.creation.box(extents=(60.0, 90.0, 200.0)).export(str(mm))
    rc, _, err = run(capsys, 'build', '--db', str(tmp_path / 'h.sqlite'), '--objects', str(mm),
                     '--workers', '0', '--no-progress')
    assert rc == 2 and 'millimetres' in err and len(err.strip().splitlines()) == 1
