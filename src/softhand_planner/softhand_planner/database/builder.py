"""The grasp database builder: every candidate of every object simulated once and stored (Sect. 7.2).

No rclpy. Orchestration only; the trial itself is injected as a *runner factory*: a picklable callable
``factory(config: TrialConfig) -> runner`` with ``runner(spec: TrialSpec) -> dict`` (the TrialResult
fields). :class:`SimTrialFactory` is the real one (one reusable pybullet GraspTrialWorld per worker).

Engines:
- ``pool`` (default): a process pool; an initializer builds one runner (one pybullet world) per worker.
- ``dask``: the same trials on an existing Dask distributed cluster given its scheduler address; each
  worker thread keeps its own runner.
- ``serial``: in this process (workers=0), for debugging.

Determinism: each trial's seed is derived from the build seed, the object id and the candidate index
(:func:`trial_seed`), never from the order or the worker, so every engine stores the same rows.
Resume: trials already stored under the same provenance are skipped; results are written one row per
transaction as they arrive, so a killed build loses at most the trials in flight.
"""

from __future__ import annotations

import hashlib
import importlib.util
import multiprocessing as mp
import pathlib
import queue
import sys
import threading
import time
from dataclasses import dataclass, field

from softhand_planner.database.candidate_set import planner_candidates
from softhand_planner.database.grasp_db import GraspDB, Provenance, config_hash, pose_key
from softhand_sim.poses import Pose

# Modules whose source decides a row: the trial's outcome, and the candidate poses it was run on
# (a changed candidate rule stores other poses under the same ids); their digest is the code version.
_TRIAL_MODULES = ('softhand_sim.emulator.grasp_trial', 'softhand_sim.emulator.hand_emulator',
                  'softhand_sim.emulator.contact_torques', 'softhand_sim.emulator.wrist_tracker',
                  'softhand_sim.engine.physics', 'softhand_sim.engine.spawn', 'softhand_sim.hand.synergy',
                  'softhand_sim.poses', 'softhand_sim.world.objects', 'softhand_sim.world.decomposition')
_CANDIDATE_MODULES = ('softhand_planner.candidates.mvbb', 'softhand_planner.candidates.grasp_poses',
                      'softhand_planner.candidates.collision', 'softhand_planner.database.candidate_set',
                      'softhand_planner.scene.hand_boxes')
# An engine's own modules, beyond those above: its rows' code version covers them too. pybullet's
# boundary (engine.pybullet_engine, engine.world) joins the shared list at its database's next rebuild;
# until then its rows keep the digest they were built with.
_ENGINE_MODULES = {'pybullet': (),
                   'mujoco': ('softhand_sim.engine.world', 'softhand_sim.engine.mujoco_engine',
                              'softhand_sim.engine.mujoco_hand', 'softhand_sim.engine.mujoco_spawn',
                              'softhand_sim.engine.mujoco_friction')}
DEFAULT_MAX_CANDIDATES = 40   # per object; the paper's 5 boxes x 40 variations = 200 is the full set
WORKER_START_TIMEOUT = 120.0  # s for every pool worker to build its world


class BuildError(RuntimeError):
    """A build that cannot start: unknown objects or hand, no candidates, a bad engine setting."""


@dataclass(frozen=True)
class TrialConfig:
    """What every trial of a build shares: the hand, the shake test, extra grasp_trial options, the
    physics engine (part of every row's provenance: one engine's label is not the other's)."""

    hand: str = 'softhand'
    shake: bool = True
    options: tuple = ()          # sorted (name, value) pairs passed to grasp_trial
    engine: str = 'pybullet'     # softhand_sim.engine.ENGINES

    def as_dict(self, seed: int) -> dict:
        return {'hand': self.hand, 'shake': self.shake, 'options': dict(self.options), 'seed': int(seed),
                'engine': self.engine}


@dataclass(frozen=True)
class TrialSpec:
    """One trial to run: the candidate pose of H in the object frame and its seed."""

    object_id: str
    candidate_index: int
    pose: tuple                  # x y z qx qy qz qw
    seed: int
    box_index: int | None = None
    candidate_score: float | None = None
    source: str = ''             # the file of a user's object (its id is the file's stem), '' = library


def _source_of(obj) -> str:
    """The absolute path a worker loads obj from: a user's mesh or URDF file ('' for library objects,
    which every worker finds by id; a file's id is only its stem)."""
    src = str(getattr(obj, 'source', '') or '')
    if src in ('', 'procedural', 'pybullet_data'):
        return ''
    return str(pathlib.Path(src).expanduser().resolve())


@dataclass
class BuildReport:
    """What a build did. elapsed counts the trial phase only (after every worker was ready)."""

    db_path: str
    runner: str                  # serial | pool | dask
    workers: int
    objects: list
    trials_total: int = 0
    trials_skipped: int = 0
    trials_run: int = 0
    successes: int = 0
    errors: list = field(default_factory=list)    # (object id, candidate index, message): not stored
    no_candidates: list = field(default_factory=list)   # object ids the planner gave no candidate for
    elapsed: float = 0.0
    startup: float = 0.0

    @property
    def trials_per_s(self) -> float:
        return self.trials_run / self.elapsed if self.elapsed > 0 else 0.0


def code_version(engine: str = 'pybullet') -> str:
    """sha256[:16] of the sources of the trial and candidate modules and the engine's own (a changed
    trial or candidate rule, or engine boundary, makes old rows stale)."""
    h = hashlib.sha256()
    for name in _TRIAL_MODULES + _CANDIDATE_MODULES + _ENGINE_MODULES.get(engine, ()):
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None:
            h.update(f'{name}:missing'.encode())
            continue
        h.update(name.encode())
        h.update(pathlib.Path(spec.origin).read_bytes())
    return 'sim-' + h.hexdigest()[:16]


def trial_seed(build_seed: int, object_id: str, candidate_index: int) -> int:
    """The seed of one trial: a digest of (build seed, object, candidate), 31 bits."""
    d = hashlib.sha256(f'{int(build_seed)}/{object_id}/{int(candidate_index)}'.encode()).digest()
    return int.from_bytes(d[:4], 'little') & 0x7FFFFFFF


# -- the real trial --------------------------------------------------------------------------------------
class SimTrialFactory:
    """Runner factory for the real grasp trial (softhand_sim.emulator.grasp_trial.GraspTrialWorld).

    reuse_world=True (default): one world per object and worker, reset between trials with
    restoreState and a restarted emulator clock, which gives bit-identical rows to a fresh world, so
    every engine and every resume stores the very same rows whatever a worker ran before (tested).
    reuse_world=False: a fresh world (pybullet DIRECT client, plane, hand, settled object) for every
    trial, 0.1-0.2 s on top of a 1-3 s trial.
    """

    def __init__(self, reuse_world: bool = True):
        self.reuse_world = bool(reuse_world)

    def __call__(self, config: TrialConfig):
        return _SimRunner(config, self.reuse_world)

    def __eq__(self, other):
        return isinstance(other, SimTrialFactory) and other.reuse_world == self.reuse_world

    def __hash__(self):
        return hash((SimTrialFactory, self.reuse_world))


class _SimRunner:
    def __init__(self, config: TrialConfig, reuse_world: bool):
        from softhand_sim.hand.model import load_hand_model

        self.config = config
        self.reuse_world = reuse_world
        self.model = load_hand_model(config.hand)
        self.world = None
        self.object_id = None
        self.obj = None

    def __call__(self, spec: TrialSpec) -> dict:
        from softhand_sim.emulator.grasp_trial import GraspTrialWorld, TrialSettings
        from softhand_sim.world.user_objects import user_object

        key = (spec.object_id, spec.source)
        if key != self.object_id:
            self.obj = user_object(spec.source or spec.object_id)   # a file read as every entry reads it
            self.object_id = key
            self._drop_world()
        if self.world is None:
            self.world = GraspTrialWorld(self.model, settings=TrialSettings(**dict(self.config.options)),
                                         engine=self.config.engine)
        try:
            res = self.world.run(self.obj, Pose.from_list(spec.pose), seed=spec.seed, shake=self.config.shake)
        finally:
            if not self.reuse_world:
                self._drop_world()
        return res.as_dict()

    def _drop_world(self) -> None:
        if self.world is not None:
            self.world.close()
            self.world = None


def _is_simulation_failure(exc: BaseException) -> bool:
    # a blown-up simulation is an outcome of the trial (stored as a failure), anything else is a bug
    return type(exc).__name__ == 'SimulationExploded'


def _run_one(runner, spec: TrialSpec):
    """(spec, result dict or None, error message or None)."""
    try:
        return spec, dict(runner(spec)), None
    except Exception as exc:  # noqa: BLE001 - reported per trial, never stored as an outcome
        if _is_simulation_failure(exc):
            return spec, {'success': False, 'reason': f'exploded: {exc}'}, None
        return spec, None, f'{type(exc).__name__}: {exc}'


# -- process pool ------------------------------------------------------------------------------------
_WORKER_RUNNER = None


def _pool_init(factory, config, ready) -> None:
    global _WORKER_RUNNER
    try:
        _WORKER_RUNNER = factory(config)
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which stops the build
        ready.put(f'{type(exc).__name__}: {exc}')
        raise
    ready.put(None)


def _pool_run(spec: TrialSpec):
    return _run_one(_WORKER_RUNNER, spec)


# -- dask ----------------------------------------------------------------------------------------------
_LOCAL = threading.local()


def _dask_run(factory, config, spec: TrialSpec):
    cache = getattr(_LOCAL, 'runners', None)
    if cache is None:
        cache = _LOCAL.runners = {}
    key = (factory, config)
    if key not in cache:
        cache[key] = factory(config)
    return _run_one(cache[key], spec)


# -- candidates ------------------------------------------------------------------------------------------
def _resolve_objects(objects, resolve):
    from softhand_sim.world.user_objects import UnitsError, user_object

    resolve = resolve or user_object   # library ids, and files checked where they enter (units)
    out = []
    for o in objects:
        if not isinstance(o, str):
            out.append(o)
            continue
        try:
            out.append(resolve(o))
        except (KeyError, ValueError) as exc:
            raise BuildError(str(exc) if isinstance(exc, UnitsError) else f'unknown object {o!r}: {exc}') \
                from exc
    return out


def expected_provenance(objects, hand: str = 'softhand', *, seed: int = 0, config: TrialConfig | None = None,
                        code: str | None = None, resolve=None) -> list:
    """The provenance a build of these objects would store now (for check_provenance)."""
    from softhand_sim.hand.model import load_hand_model

    config = config or TrialConfig(hand=hand)
    model = load_hand_model(config.hand)
    code = code or code_version(config.engine)
    chash = config_hash(config.as_dict(seed))
    return [Provenance(o.id, o.mesh_hash, config.hand, model.params_hash, code, chash, config.engine)
            for o in _resolve_objects(objects, resolve)]


# -- the build -------------------------------------------------------------------------------------------
def build(db, objects, *, config: TrialConfig | None = None, seed: int = 0, workers: int = 2,
          scheduler: str | None = None, max_candidates: int = DEFAULT_MAX_CANDIDATES,
          factory=None, candidates_fn=None, resolve=None, code: str | None = None,
          progress: bool = True, hand_model=None) -> BuildReport:
    """Simulate every not yet stored candidate of every object and store the results.

    db: a GraspDB or a path. objects: ids (or ObjectSpecs). workers: pool size (0 = in this process).
    scheduler: a Dask scheduler address ('tcp://host:8786') or a distributed.Client: use Dask instead of
    the pool. factory: the runner factory (default SimTrialFactory()). candidates_fn(obj, hand_model,
    max_candidates, seed) -> [(pose, box index, score)] (default: the planner's). code: the code version
    stored with each row (default code_version(config.engine))."""
    config = config or TrialConfig()
    if workers < 0:
        raise BuildError(f'workers must be >= 0, got {workers}')
    if max_candidates < 1:
        raise BuildError(f'max_candidates must be >= 1, got {max_candidates}')
    if not objects:
        raise BuildError('no objects to build')
    from softhand_sim.engine import ENGINES
    if config.engine not in ENGINES:
        raise BuildError(f'unknown engine {config.engine!r}; engines: {", ".join(ENGINES)}')
    factory = factory or SimTrialFactory()
    candidates_fn = candidates_fn or planner_candidates
    code = code or code_version(config.engine)
    if hand_model is None:
        from softhand_sim.hand.model import load_hand_model
        try:
            hand_model = load_hand_model(config.hand)
        except (OSError, ValueError, KeyError) as exc:
            raise BuildError(f'unknown hand {config.hand!r}: {exc}') from exc
    objs = _resolve_objects(objects, resolve)
    own_db = not isinstance(db, GraspDB)
    store = GraspDB(db, engine=config.engine) if own_db else db
    runner = 'dask' if scheduler is not None else ('pool' if workers > 0 else 'serial')
    report = BuildReport(str(store.path), runner, workers, [o.id for o in objs])
    cfg = config.as_dict(seed)
    chash = config_hash(cfg)
    try:
        specs, provs = [], {}
        for obj in objs:
            cands = candidates_fn(obj, hand_model, max_candidates, seed)
            if not cands:
                report.no_candidates.append(obj.id)
            prov = Provenance(obj.id, obj.mesh_hash, config.hand, hand_model.params_hash, code, chash,
                              config.engine)
            provs[obj.id] = prov
            store.set_current(prov, cfg, len(cands))
            done = store.finished(prov)
            for k, (pose, box, score) in enumerate(cands):
                values = tuple(pose.as_list() if isinstance(pose, Pose) else map(float, pose))
                report.trials_total += 1
                if (k, pose_key(values)) in done:
                    report.trials_skipped += 1
                    continue
                specs.append(TrialSpec(obj.id, k, values, trial_seed(seed, obj.id, k), box, score,
                                       _source_of(obj)))
        build_id = store.begin_build(config.hand, report.objects, cfg, code, runner)
        status = 'failed'
        try:
            _execute(store, specs, provs, report, factory, config, workers, scheduler, progress)
            status = 'finished'
        finally:
            store.end_build(build_id, report.trials_run, status)
    finally:
        if own_db:
            store.close()
    return report


def _progress_bar(total: int, initial_skipped: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc='grasp trials', unit='trial', file=sys.stderr, disable=not enabled,
                dynamic_ncols=True, postfix={'skipped': initial_skipped, 'success': '-'})


def _execute(store, specs, provs, report, factory, config, workers, scheduler, progress) -> None:
    bar = _progress_bar(len(specs), report.trials_skipped, progress and bool(specs))

    def record(item):
        spec, result, error = item
        if error is not None:
            report.errors.append((spec.object_id, spec.candidate_index, error))
        else:
            store.add_trial(provs[spec.object_id], spec.candidate_index, spec.pose, result, seed=spec.seed,
                            box_index=spec.box_index, candidate_score=spec.candidate_score)
            report.trials_run += 1
            report.successes += bool(result.get('success'))
        bar.update(1)
        bar.set_postfix(skipped=report.trials_skipped,
                        success=f'{100.0 * report.successes / max(1, report.trials_run):.0f}%', refresh=False)

    try:
        if not specs:
            return
        if scheduler is not None:
            _execute_dask(specs, factory, config, scheduler, record, report)
        elif workers == 0:
            t0 = time.perf_counter()
            runner = factory(config)
            report.startup = time.perf_counter() - t0
            t0 = time.perf_counter()
            for spec in specs:
                record(_run_one(runner, spec))
            report.elapsed = time.perf_counter() - t0
        else:
            _execute_pool(specs, factory, config, workers, record, report)
    finally:
        bar.close()


def _execute_pool(specs, factory, config, workers, record, report) -> None:
    # spawn: a fresh interpreter per worker (no forked locks or pybullet state from the parent)
    ctx = mp.get_context('spawn')
    ready = ctx.Queue()
    n = min(workers, len(specs))
    t0 = time.perf_counter()
    with ctx.Pool(n, initializer=_pool_init, initargs=(factory, config, ready)) as pool:
        started, seen = 0, set()
        deadline = time.monotonic() + WORKER_START_TIMEOUT
        while started < n:   # the clock starts when every worker holds its world
            try:
                err = ready.get(timeout=0.5)
            except queue.Empty:
                # a worker that dies before its initializer (e.g. a script without a __main__ guard
                # under spawn) is replaced by the pool for ever: more processes than workers means
                # they die at start
                seen |= {w.pid for w in getattr(pool, '_pool', [])}
                if len(seen) > 2 * n or time.monotonic() > deadline:
                    raise BuildError(f'the pool workers did not start ({len(seen)} processes for {n} '
                                     'workers); a script calling build() needs an '
                                     "`if __name__ == '__main__':` guard") from None
                continue
            if err is not None:
                raise BuildError(f'a pool worker could not create its trial runner: {err}')
            started += 1
        report.startup = time.perf_counter() - t0
        t0 = time.perf_counter()
        for item in pool.imap_unordered(_pool_run, specs, chunksize=1):
            record(item)
        report.elapsed = time.perf_counter() - t0


def _execute_dask(specs, factory, config, scheduler, record, report) -> None:
    from distributed import Client, as_completed

    own = not isinstance(scheduler, Client)
    client = Client(scheduler, timeout='30s') if own else scheduler
    try:
        report.workers = len(client.scheduler_info().get('workers', {}))
        t0 = time.perf_counter()
        futures = [client.submit(_dask_run, factory, config, s, pure=False) for s in specs]
        for fut in as_completed(futures):
            record(fut.result())
            fut.release()
        report.elapsed = time.perf_counter() - t0
    finally:
        if own:
            client.close()
