"""The SQLite grasp store: keys, resume sets, stale separation, refusal of bad files, quality score."""

import dataclasses
import sqlite3
import threading

import pytest

from softhand_planner.database.grasp_db import (
    GraspDB,
    GraspDBError,
    Provenance,
    UnknownObjectError,
    check_provenance,
    default_db_path,
    pose_key,
    quality_score,
)
from softhand_sim.poses import Pose

PROV = Provenance('soap', 'm1', 'softhand', 'h1', 'c1', 'cfg1')


def _result(success=True, margin=0.1, slip=0.01):
    return {'success': success, 'object_rise': 0.19, 'lift_margin': margin, 'slip': slip,
            'shake_survived': None, 'contact_count': 7, 'peak_penetration': 0.001, 'sim_time': 2.5,
            'wall_time': 1.0, 'reason': 'lifted' if success else 'dropped', 'finger_forces': [1.0, 2.0]}


def _fill(db, prov=PROV, n=4):
    db.set_current(prov, {'seed': 0}, n)
    for k in range(n):
        db.add_trial(prov, k, Pose((0.01 * k, 0, 0.05)), _result(success=k % 2 == 0, margin=0.05 * k),
                     seed=k, box_index=0, candidate_score=1.0)


def test_roundtrip_order_and_resume_set(tmp_path):
    path = tmp_path / 'g.sqlite'
    with GraspDB(path) as db:
        _fill(db)
        assert len(db.finished(PROV)) == 4
        # the same trial again is ignored, the first row kept
        assert not db.add_trial(PROV, 0, Pose((0.0, 0, 0.05)), _result(success=False), seed=0)
        got = db.grasps('soap', 'softhand')
        assert [g.candidate_index for g in got] == [2, 0]          # quality: margin 0.1 beats 0.0
        assert got[0].quality > got[1].quality > 0
        assert got[0].pose.position[0] == pytest.approx(0.02)
        assert len(db.grasps('soap', 'softhand', successful_only=False)) == 4
        row = db.rows('soap')[0]
        assert row['extra'] == '{"finger_forces": [1.0, 2.0]}'
        assert db.stats()[0]['success_rate'] == pytest.approx(0.5)
    # reopening finds the same content (WAL checkpointed or not)
    with GraspDB(path, readonly=True) as db:
        assert len(db.rows()) == 4
        with pytest.raises(GraspDBError, match='read-only'):
            db.add_trial(PROV, 9, Pose(), _result(), seed=0)


def test_stale_rows_are_separated(tmp_path):
    with GraspDB(tmp_path / 'g.sqlite') as db:
        _fill(db)
        new = Provenance('soap', 'm2', 'softhand', 'h1', 'c1', 'cfg1')   # the mesh changed
        _fill(db, new, 2)
        assert [g.candidate_index for g in db.grasps('soap', 'softhand')] == [0]
        assert len(db.rows()) == 2 and len(db.rows(include_stale=True)) == 6
        assert db.stale_count() == 4
        with pytest.raises(GraspDBError, match='stale'):
            db.grasps('soap', 'softhand', mesh_hash='m1')
        rep = check_provenance(db, [PROV])
        assert not rep.fresh and rep.stale == (('soap', 'mesh hash'),)
        assert check_provenance(db, [new]).fresh
        assert db.prune_stale() == 4 and db.stale_count() == 0


def test_pruning_gives_the_space_back(tmp_path):
    path = tmp_path / 'g.sqlite'
    with GraspDB(path) as db:
        _fill(db, n=2000)
        _fill(db, Provenance('soap', 'm2', 'softhand', 'h1', 'c1', 'cfg1'), 2)
        pages = db._con.execute('PRAGMA page_count').fetchone()[0]
        assert db.prune_stale() == 2000
        assert db._con.execute('PRAGMA freelist_count').fetchone()[0] == 0
        assert db._con.execute('PRAGMA page_count').fetchone()[0] < pages / 4
        assert len(db.rows()) == 2


def test_provenance_report_missing_and_incomplete(tmp_path):
    with GraspDB(tmp_path / 'g.sqlite') as db:
        db.set_current(PROV, {}, 5)
        db.add_trial(PROV, 0, Pose(), _result(), seed=0)
        rep = check_provenance(db, [PROV, Provenance('drill', 'm', 'softhand', 'h1', 'c1', 'cfg1')])
        assert rep.missing == ('drill',) and rep.incomplete == (('soap', 1, 5),)
        assert 'missing: drill' in rep.summary()


def test_a_renamed_file_is_the_object_its_content_was_built_as(tmp_path):
    """A file's rows are kept under the name it was built from; the same content under another name
    (a moved or renamed copy) is that object to the report, while new content is missing."""
    built = Provenance('tea_box', 'mesh_of_the_box', 'softhand', 'h1', 'c1', 'cfg1')
    with GraspDB(tmp_path / 'g.sqlite') as db:
        _fill(db, built, n=3)
        renamed = dataclasses.replace(built, object_id='renamed')
        assert check_provenance(db, [renamed]).fresh
        assert db.ids_of_mesh('mesh_of_the_box', 'softhand', 'pybullet') == ['tea_box']
        edited = dataclasses.replace(built, object_id='renamed', mesh_hash='other_mesh')
        assert check_provenance(db, [edited]).missing == ('renamed',)
        stale = dataclasses.replace(renamed, code_version='c2')
        assert check_provenance(db, [stale]).stale == (('tea_box', 'code version'),)


def test_unknown_object_and_empty_answers(tmp_path):
    with GraspDB(tmp_path / 'g.sqlite') as db:
        with pytest.raises(UnknownObjectError, match='holds no objects'):
            db.grasps('nothing', 'softhand')
        _fill(db)
        with pytest.raises(UnknownObjectError, match="no grasps of object 'drill'.*holds: soap"):
            db.grasps('drill', 'softhand')
        assert db.stats('threefinger') == []


def test_not_sqlite_is_refused(tmp_path):
    path = tmp_path / 'g.sqlite'
    path.write_text('object,rotation,translation,success\nsoap,1,0,0\n')
    with pytest.raises(GraspDBError, match='not a SQLite database'):
        GraspDB(path)
    assert path.read_text().startswith('object')   # never overwritten


def test_foreign_sqlite_is_refused(tmp_path):
    path = tmp_path / 'other.sqlite'
    con = sqlite3.connect(path)
    con.execute('CREATE TABLE songs (title TEXT)')
    con.commit()
    con.close()
    with pytest.raises(GraspDBError, match='another application.*songs'):
        GraspDB(path)


def test_damaged_file_is_refused(tmp_path):
    path = tmp_path / 'g.sqlite'
    with GraspDB(path) as db:
        db.set_current(PROV, {}, 300)
        for k in range(300):   # several pages of rows
            db.add_trial(PROV, k, Pose((0.001 * k, 0, 0)), _result(), seed=k)
    data = bytearray(path.read_bytes())
    assert len(data) > 8 * 4096
    data[4096 * 3: 4096 * 6] = b'\xa5' * (3 * 4096)   # scribble over pages 4..6
    path.write_bytes(bytes(data))
    with pytest.raises(GraspDBError, match='damaged|not a grasp database'):
        GraspDB(path)


def test_truncated_header_refused_and_missing_readonly(tmp_path):
    path = tmp_path / 'g.sqlite'
    with GraspDB(path) as db:
        _fill(db)
    path.write_bytes(path.read_bytes()[:10])
    with pytest.raises(GraspDBError, match='not a SQLite database'):
        GraspDB(path)
    with pytest.raises(GraspDBError, match='no grasp database'):
        GraspDB(tmp_path / 'none.sqlite', readonly=True)


def test_two_writers_do_not_corrupt(tmp_path):
    path = tmp_path / 'g.sqlite'
    GraspDB(path).close()
    errors = []

    def writer(offset):
        try:
            with GraspDB(path) as db:
                db.set_current(PROV, {}, 60)
                for k in range(60):
                    db.add_trial(PROV, (k + offset) % 60, Pose((0.001 * ((k + offset) % 60), 0, 0)),
                                 _result(), seed=0)
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(o,)) for o in (0, 30)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors
    with GraspDB(path) as db:
        rows = db.rows()
        assert len(rows) == 60 and len({r['candidate_index'] for r in rows}) == 60


def test_quality_score_and_keys(monkeypatch, tmp_path):
    assert quality_score(False, 1.0, 0.0, True) == 0.0
    full = quality_score(True, 0.2, 0.0, True)
    assert full == pytest.approx(1.0)
    assert quality_score(True, 0.2, 0.0, None) == pytest.approx(0.9)
    assert quality_score(True, 0.075, 0.025, False) == pytest.approx(0.375 + 0.15)
    assert quality_score(True, float('nan'), None, None) == pytest.approx(0.1)
    assert pose_key([0, 0, 0, 0, 0, 0, 1]) == pose_key([1e-9, 0, 0, 0, 0, 0, 1])
    assert pose_key([0, 0, 0, 0, 0, 0, 1]) != pose_key([1e-5, 0, 0, 0, 0, 0, 1])
    with pytest.raises(ValueError, match='7 finite'):
        pose_key([0, 0, float('nan'), 0, 0, 0, 1])
    monkeypatch.setenv('SOFTHAND_GRASP_DB', str(tmp_path / 'x.sqlite'))
    assert default_db_path() == tmp_path / 'x.sqlite'
    monkeypatch.delenv('SOFTHAND_GRASP_DB')
    monkeypatch.setenv('XDG_DATA_HOME', str(tmp_path))
    assert default_db_path() == tmp_path / 'softhand' / 'grasps.sqlite'


def test_closed_configuration_is_stored_with_the_row(tmp_path):
    q = {'thumb_abd': 0.5, 'index_inner': 0.31}
    with GraspDB(tmp_path / 'g.sqlite') as db:
        db.set_current(PROV, {}, 2)
        db.add_trial(PROV, 0, Pose((0, 0, 0.1)), {**_result(), 'closed_q': q}, seed=1)
        db.add_trial(PROV, 1, Pose((0, 0, 0.2)), _result(margin=0.05), seed=2)
        got = {g.candidate_index: g.closed_q for g in db.grasps('soap', 'softhand')}
    assert got == {0: q, 1: None}


def _read_without_write_rights(folder, code: str):
    """Run `code` (which prints its outcome) with the folder's write bits off; as root, without the
    capability that lets root write anywhere (setpriv drops it)."""
    import os
    import shutil
    import subprocess
    import sys

    cmd = [sys.executable, '-c', code]
    if os.geteuid() == 0:
        if shutil.which('setpriv') is None:
            pytest.skip('running as root without setpriv: a read-only folder cannot be made')
        drop = '-dac_override,-dac_read_search'
        cmd = ['setpriv', '--bounding-set', drop, '--inh-caps', drop, *cmd]
    folder.chmod(0o555)
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    finally:
        folder.chmod(0o755)


@pytest.mark.parametrize('pending_log', [False, True])
def test_a_wal_database_in_a_read_only_folder_opens_read_only(pending_log):
    """A reader of a WAL database makes its -shm index beside the file; in a read-only folder the
    closed database is read all the same, and one whose log still holds changes gets one clear line."""
    import pathlib
    import shutil
    import tempfile

    folder = pathlib.Path(tempfile.mkdtemp(prefix='ro-db-'))
    folder.chmod(0o755)
    try:
        path = folder / 'g.sqlite'
        with GraspDB(path) as db:
            _fill(db)
            if pending_log:     # a copy taken while a writer holds un-checkpointed changes
                db._con.execute('PRAGMA wal_autocheckpoint = 0')
                db.add_trial(PROV, 7, Pose((0.3, 0, 0.05)), _result(), seed=7)
                shutil.copy(path, folder / 'copy.sqlite')
                shutil.copy(folder / 'g.sqlite-wal', folder / 'copy.sqlite-wal')
        target = folder / ('copy.sqlite' if pending_log else 'g.sqlite')
        code = ('from softhand_planner.database.grasp_db import GraspDB, GraspDBError\n'
                'try:\n'
                f'    with GraspDB({str(target)!r}, readonly=True) as db: print("rows", len(db.rows()))\n'
                'except GraspDBError as e: print("refused:", e)\n')
        out = _read_without_write_rights(folder, code)
        assert out.returncode == 0 and 'Traceback' not in out.stderr, out.stderr
        if pending_log:
            assert out.stdout.startswith('refused:') and 'write-ahead log' in out.stdout, out.stdout
            assert 'damaged' not in out.stdout
        else:
            assert out.stdout.strip() == 'rows 4', out.stdout + out.stderr
    finally:
        shutil.rmtree(folder)


MUJOCO = Provenance('soap', 'm1', 'softhand', 'h1', 'c1', 'cfg-mujoco', 'mujoco')


def test_two_engines_in_one_file_and_a_disputed_grasp_ranks_last(tmp_path):
    from softhand_planner.database.engine_labels import compare_engines

    path = tmp_path / 'g.sqlite'
    with GraspDB(path) as db:
        _fill(db)                                   # pybullet: candidates 0 and 2 held, 2 the better
        db.set_current(MUJOCO, {'engine': 'mujoco'}, 4)
        for k in range(4):                          # MuJoCo: 0 and 3 held: disagrees on 2 and 3
            db.add_trial(MUJOCO, k, Pose((0.01 * k, 0, 0.05)), _result(success=k in (0, 3)), seed=k)
        assert db.engines('soap', 'softhand') == ['mujoco', 'pybullet']
        assert [s['engine'] for s in db.stats()] == ['mujoco', 'pybullet']
    with GraspDB(path, readonly=True) as db:
        got = db.grasps('soap', 'softhand')
        assert [(g.candidate_index, g.disputed) for g in got] == [(0, False), (2, True)]
        assert db.current('soap', 'softhand', 'mujoco') == MUJOCO
        on_mujoco = GraspDB(path, readonly=True, engine='mujoco')
        assert [(g.candidate_index, g.disputed) for g in on_mujoco.grasps('soap', 'softhand')] == \
            [(0, False), (3, True)]
        on_mujoco.close()
        result = compare_engines(db)
    assert (result['compared'], result['agree'], result['agreement']) == (4, 2, 0.5)
    assert [d['candidate'] for d in result['objects'][0]['disagreements']] == [2, 3]
    with GraspDB(path) as db:   # rebuilding one engine's labels leaves the other's current
        db.set_current(dataclasses.replace(PROV, config_hash='cfg2'), {}, 4)
        assert db.current('soap', 'softhand', 'mujoco') == MUJOCO
        assert db.stale_count() == 4


def test_a_version_1_file_is_read_as_it_is_and_upgraded_by_a_writer(tmp_path):
    path = tmp_path / 'v1.sqlite'
    with GraspDB(path) as db:
        _fill(db)
    con = sqlite3.connect(path)    # the file as schema 1 wrote it: no engine in current
    con.executescript("""
        CREATE TABLE c1 AS SELECT object_id, hand_id, mesh_hash, hand_hash, code_version, config_hash,
                                  config, candidates FROM current;
        DROP TABLE current; ALTER TABLE c1 RENAME TO current; PRAGMA user_version = 1;""")
    con.close()
    with GraspDB(path, readonly=True) as db:
        assert [g.candidate_index for g in db.grasps('soap', 'softhand')] == [2, 0]
        assert db.engines() == ['pybullet']
    assert sqlite3.connect(path).execute('PRAGMA user_version').fetchone()[0] == 1   # untouched
    with GraspDB(path) as db:
        assert db.current('soap', 'softhand') == PROV
    con = sqlite3.connect(path)
    assert con.execute('PRAGMA user_version').fetchone()[0] == 2
    assert [r[1] for r in con.execute('PRAGMA table_info(current)')][-1] == 'engine'


def test_a_copy_is_looked_up_under_the_object_it_copies(tmp_path):
    """A scene's copy of a library object ('ball_085#3') has the grasps of the object itself."""
    from softhand_sim.world.objects import get_object

    copy = get_object('ball_085#3')
    built = Provenance('ball_085', copy.mesh_hash, 'softhand', 'h1', 'c1', 'cfg1')
    with GraspDB(tmp_path / 'g.sqlite') as db:
        _fill(db, built, n=2)
        assert db.stored_id(copy, 'softhand') == 'ball_085'
        assert [g.candidate_index for g in db.grasps(db.stored_id(copy, 'softhand'), 'softhand',
                                                      mesh_hash=copy.mesh_hash)] == [0]
