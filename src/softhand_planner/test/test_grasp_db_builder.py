"""The builder's orchestration with an injected deterministic trial: pool, serial and Dask agree,
resume skips finished trials, a SIGKILLed build resumes to the table of an uninterrupted one."""

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass

import pytest

from softhand_planner.database.builder import BuildError, TrialConfig, build, code_version, trial_seed
from softhand_planner.database.grasp_db import GraspDB
from softhand_sim.poses import Pose

HERE = os.path.dirname(os.path.abspath(__file__))


@dataclass(frozen=True)
class FakeObject:
    id: str
    mesh_hash: str


class DigestTrialFactory:
    """A trial whose outcome is a digest of (pose, seed): deterministic, order-free, worker-free.
    It replaces the physics so that the orchestration (the thing under test) runs in milliseconds;
    delay makes trials take wall time so that a build can be killed mid-run."""

    def __init__(self, delay=0.0):
        self.delay = delay

    def __call__(self, config):
        def run(spec):
            if self.delay:
                time.sleep(self.delay)
            d = hashlib.sha256(repr((spec.pose, spec.seed, config.hand)).encode()).digest()
            ok = d[0] % 3 == 0
            return {'success': ok, 'object_rise': d[1] / 1000.0, 'lift_margin': d[2] / 1000.0 if ok else 0.0,
                    'slip': d[3] / 10000.0, 'shake_survived': bool(d[4] % 2) if ok else None,
                    'contact_count': d[5] % 10, 'peak_penetration': 0.0, 'sim_time': 2.5,
                    'wall_time': time.perf_counter(), 'reason': 'lifted' if ok else 'dropped'}
        return run

    def __eq__(self, other):
        return isinstance(other, DigestTrialFactory) and other.delay == self.delay

    def __hash__(self):
        return hash(self.delay)


def grid_candidates(obj, hand_model, max_candidates, seed):
    return [(Pose((0.01 * k, -0.005 * k, 0.08), (0, 0, 0.1 * k, 1)), k % 3, 1.0 - 0.01 * k)
            for k in range(max_candidates)]


def resolve(oid):
    if oid.startswith('unknown'):
        raise KeyError(f'no object {oid}')
    return FakeObject(oid, 'mesh-' + oid)


KW = dict(config=TrialConfig('softhand', shake=True), factory=DigestTrialFactory(),
          candidates_fn=grid_candidates,
          resolve=resolve, code='test-code', progress=False)


def test_serial_build_then_resume_skips(tmp_path):
    path = tmp_path / 'g.sqlite'
    rep = build(path, ['soap', 'drill'], workers=0, max_candidates=6, **KW)
    assert (rep.trials_total, rep.trials_run, rep.trials_skipped) == (12, 12, 0)
    again = build(path, ['soap', 'drill'], workers=0, max_candidates=8, **KW)
    assert (again.trials_run, again.trials_skipped) == (4, 12)
    with GraspDB(path) as db:
        rows = db.rows()
        assert len(rows) == 16
        assert {r['seed'] for r in rows if r['object_id'] == 'soap' and r['candidate_index'] == 3} == {
            trial_seed(0, 'soap', 3)}
        assert [b['status'] for b in db.builds()] == ['finished', 'finished']


def test_pool_serial_and_dask_agree(tmp_path):
    distributed = pytest.importorskip('distributed')
    serial = tmp_path / 's.sqlite'
    pool = tmp_path / 'p.sqlite'
    dask = tmp_path / 'd.sqlite'
    build(serial, ['soap', 'drill'], workers=0, max_candidates=5, **KW)
    rep = build(pool, ['soap', 'drill'], workers=2, max_candidates=5, **KW)
    assert rep.runner == 'pool' and rep.trials_run == 10
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        rep = build(dask, ['soap', 'drill'], scheduler=cluster.scheduler_address, max_candidates=5, **KW)
    assert rep.runner == 'dask' and rep.workers == 2 and rep.trials_run == 10
    tables = []
    for path in (serial, pool, dask):
        with GraspDB(path) as db:
            tables.append(db.rows(deterministic=True))
    assert tables[0] == tables[1] == tables[2]
    assert any(r['success'] for r in tables[0]) and not all(r['success'] for r in tables[0])


def test_bad_build_input(tmp_path):
    with pytest.raises(BuildError, match="unknown object 'unknown_thing'"):
        build(tmp_path / 'g.sqlite', ['soap', 'unknown_thing'], workers=0, **KW)
    with pytest.raises(BuildError, match='no objects'):
        build(tmp_path / 'g.sqlite', [], workers=0, **KW)
    with pytest.raises(BuildError, match='workers'):
        build(tmp_path / 'g.sqlite', ['soap'], workers=-1, **KW)


def test_errors_are_reported_not_stored(tmp_path):
    class Broken(DigestTrialFactory):
        def __call__(self, config):
            inner = super().__call__(config)

            def run(spec):
                if spec.candidate_index == 1:
                    raise ValueError('bad candidate')
                return inner(spec)
            return run

    kw = dict(KW, factory=Broken())
    rep = build(tmp_path / 'g.sqlite', ['soap'], workers=0, max_candidates=3, **kw)
    assert rep.trials_run == 2 and rep.errors == [('soap', 1, 'ValueError: bad candidate')]
    with GraspDB(tmp_path / 'g.sqlite') as db:
        assert sorted(r['candidate_index'] for r in db.rows()) == [0, 2]


_SCRIPT = textwrap.dedent('''
    import sys
    sys.path.insert(0, {here!r})
    import test_grasp_db_builder as t
    from softhand_planner.database.builder import build
    if __name__ == '__main__':   # spawned pool workers import this file too
        kw = dict(t.KW, factory=t.DigestTrialFactory(delay={delay}))
        build(sys.argv[1], ['soap', 'drill'], workers=2, max_candidates=15, **kw)
''')


def test_sigkill_mid_build_then_resume_equals_uninterrupted(tmp_path):
    killed = tmp_path / 'killed.sqlite'
    whole = tmp_path / 'whole.sqlite'
    script = tmp_path / 'builder.py'
    script.write_text(_SCRIPT.format(here=HERE, delay=0.1))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen([sys.executable, str(script), str(killed)], env=env, start_new_session=True,
                            stderr=subprocess.PIPE)
    n = 0
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
            if killed.exists():
                try:
                    with GraspDB(killed, readonly=True, check=False) as db:
                        n = len(db.rows(include_stale=True))
                except Exception:  # noqa: BLE001 - the file is being created
                    n = 0
                if n >= 6:
                    break
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
    finally:
        os.killpg(proc.pid, signal.SIGKILL)   # the builder and its pool workers, mid-run
        proc.wait(10)
        proc.stderr.close()
    with GraspDB(killed) as db:   # opens cleanly: no partial rows
        partial = db.rows()
        assert 6 <= len(partial) < 30
        assert db.builds()[-1]['status'] == 'running'   # the killed build never finished
    rep = build(killed, ['soap', 'drill'], workers=2, max_candidates=15, **KW)
    assert rep.trials_skipped == len(partial) and rep.trials_run == 30 - len(partial)
    build(whole, ['soap', 'drill'], workers=0, max_candidates=15, **KW)
    with GraspDB(killed) as a, GraspDB(whole) as b:
        assert a.rows(deterministic=True) == b.rows(deterministic=True)
        assert len(a.rows(include_stale=True)) == 30


@pytest.mark.slow
def test_real_trials_pool_and_dask_agree(tmp_path):
    """Real physics and the planner's candidates: a 2-worker pool and a Dask LocalCluster store the same
    rows (bit for bit, wall time aside)."""
    distributed = pytest.importorskip('distributed')
    kw = dict(config=TrialConfig('softhand', shake=False), max_candidates=3, progress=False)
    pool = build(tmp_path / 'p.sqlite', ['mug'], workers=2, **kw)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        dask = build(tmp_path / 'd.sqlite', ['mug'], scheduler=cluster.scheduler_address, **kw)
    assert pool.trials_run == dask.trials_run == 3 and not pool.errors and not dask.errors
    with GraspDB(tmp_path / 'p.sqlite') as a, GraspDB(tmp_path / 'd.sqlite') as b:
        ra, rb = a.rows(deterministic=True), b.rows(deterministic=True)
    assert len(ra) == 3 and ra == rb
    assert all(r['sim_time'] > 0 for r in ra)   # simulated, not rejected before the trial


def test_two_builder_processes_on_one_file(tmp_path):
    """Two builders started together on the same file: no error, no duplicate, the complete table."""
    shared, alone = tmp_path / 'shared.sqlite', tmp_path / 'alone.sqlite'
    script = tmp_path / 'builder.py'
    script.write_text(_SCRIPT.format(here=HERE, delay=0.02))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    procs = [subprocess.Popen([sys.executable, str(script), str(shared)], env=env, stderr=subprocess.PIPE)
             for _ in range(2)]
    for p in procs:
        try:
            _, err = p.communicate(timeout=90)
        except subprocess.TimeoutExpired:
            p.kill()
            raise
        assert p.returncode == 0, err.decode()[-2000:]
    build(alone, ['soap', 'drill'], workers=0, max_candidates=15, **KW)
    with GraspDB(shared) as a, GraspDB(alone) as b:
        assert len(a.rows(include_stale=True)) == 30
        assert a.rows(deterministic=True) == b.rows(deterministic=True)
        assert [x['status'] for x in a.builds()] == ['finished', 'finished']


def test_the_code_version_covers_the_candidate_rules(monkeypatch):
    """A row's provenance covers the code that made its candidate pose, not only the trial: a changed
    candidate rule (mvbb, grasp_poses, the build's candidate set) must make old rows stale."""
    from softhand_planner.database import builder

    full = builder.code_version()
    for name in ('softhand_planner.candidates.mvbb', 'softhand_planner.candidates.grasp_poses',
                 'softhand_planner.database.candidate_set'):
        monkeypatch.setattr(builder, '_CANDIDATE_MODULES',
                            tuple(m for m in builder._CANDIDATE_MODULES if m != name))
        assert builder.code_version() != full, name
        monkeypatch.undo()


@pytest.mark.parametrize('workers', [0, 1])
def test_a_users_mesh_is_built_from_its_path(tmp_path, workers):
    """The workers load a user's object from its file: its id is only the file's stem, which they
    once looked up in the library ('unknown object id') and stored nothing."""
    import trimesh

    from softhand_planner.database.grasp_db import GraspDB

    mesh = tmp_path / 'users' / 'tall_tea_box.obj'
    mesh.parent.mkdir()
    trimesh.creation.box((0.06, 0.05, 0.09)).export(mesh)
    rep = build(tmp_path / 'g.sqlite', [str(mesh)], workers=workers, max_candidates=2, progress=False)
    assert not rep.errors and rep.trials_run == 2, rep.errors
    with GraspDB(tmp_path / 'g.sqlite', readonly=True) as db:
        assert len(db.rows('tall_tea_box')) == 2


def test_the_physics_engine_is_part_of_a_rows_provenance(tmp_path):
    from softhand_planner.database.builder import expected_provenance

    pb, mj = (expected_provenance(['soap_bar'], config=TrialConfig('softhand', engine=e))[0]
              for e in ('pybullet', 'mujoco'))
    assert pb.config_hash != mj.config_hash and (pb.engine, mj.engine) == ('pybullet', 'mujoco')
    assert (pb.code_version, mj.code_version) == (code_version('pybullet'), code_version('mujoco'))
    with pytest.raises(BuildError, match='unknown engine'):
        build(tmp_path / 'x.sqlite', ['soap_bar'], config=TrialConfig('softhand', engine='ode'), workers=0)


def test_mujoco_rows_cover_mujocos_boundary(monkeypatch):
    """MuJoCo's rows are stale when its engine modules change; pybullet's digest does not see them."""
    from softhand_planner.database import builder

    pybullet, mujoco = builder.code_version('pybullet'), builder.code_version('mujoco')
    assert pybullet != mujoco
    monkeypatch.setitem(builder._ENGINE_MODULES, 'mujoco', ('softhand_sim.engine.mujoco_hand',))
    assert builder.code_version('mujoco') != mujoco and builder.code_version('pybullet') == pybullet
