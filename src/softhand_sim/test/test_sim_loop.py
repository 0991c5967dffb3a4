"""The simulation loop without ROS (emulator/sim_loop): a real SimWorld in the table scene, a fake face
that records what the loop publishes and hands it commands as the ROS face does (from the loop thread,
the newest step command only)."""

import math
import queue
import time

import numpy as np
import pybullet as p
import pytest

from softhand_sim.emulator.sim_loop import (
    LockStep,
    PoseCommand,
    RealTime,
    SimLoop,
    StepCommand,
    TwistCommand,
)
from softhand_sim.emulator.sim_world import SimWorld, check_pose, check_synergy

STEP_NS = 10_000_000


class FakeFace:
    """A LoopFace that records; commands put by the test reach the inbox when the loop takes them."""

    def __init__(self):
        self.loop = None
        self.commands = queue.Queue()   # (inbox slot, value)
        self.answers = queue.Queue()    # StepCommand
        self.steps = []                 # (sim time ns, full)
        self.scenes = 0
        self.cameras = 0
        self.diagnostics = []
        self.warnings = []
        self.errors = []

    def take_commands(self) -> bool:
        got = False
        while True:
            try:
                slot, value = self.commands.get_nowait()
            except queue.Empty:
                return got
            got = True
            getattr(self.loop.inbox, f'put_{slot}')(value)

    def take_step_command(self) -> None:
        latest = None
        while not self.answers.empty():
            latest = self.answers.get_nowait()
        if latest is not None:
            self.loop.inbox.step = latest

    def publish_step(self, full: bool = False) -> None:
        self.steps.append((self.loop.world.sim_time_ns, full))

    def publish_scene(self) -> None:
        self.scenes += 1

    def publish_camera(self) -> None:
        self.cameras += 1

    def publish_diagnostics(self, status) -> None:
        self.diagnostics.append(status)

    def warn(self, text: str) -> None:
        self.warnings.append(text)

    def error(self, text: str) -> None:
        self.errors.append(text)

    def ok(self) -> bool:
        return True


def wait_for(cond, timeout=10.0, what='the condition'):
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f'timed out waiting for {what}')
        time.sleep(0.002)


@pytest.fixture
def make_loop():
    loops = []

    def make(pacing, paused=False, **kw):
        face = FakeFace()
        kw.setdefault('real_time_factor', 0.0)
        kw.setdefault('diagnostics_period', 0.05)
        loop = SimLoop(SimWorld(scene='table', seed=2), face, pacing, **kw)
        face.loop = loop
        loops.append(loop)
        if paused:
            loop.set_paused(True)
        loop.start()
        return loop, face

    yield make
    for loop in loops:
        loop.close()


def test_lockstep_steps_once_per_answer_to_the_current_stamp(make_loop):
    loop, face = make_loop(LockStep())
    wait_for(lambda: face.steps, what='the first state')
    time.sleep(0.3)
    assert loop.world.steps == 0, 'stepped without an answer'
    assert face.steps[0] == (0, True), 'the waiting state is published (with the scene) at once'
    for k in range(5):
        t = loop.world.sim_time_ns
        assert t == k * STEP_NS
        face.answers.put(StepCommand(t, 0.5))
        wait_for(lambda k=k: loop.world.steps == k + 1, what='one step')
        time.sleep(0.02)
        assert loop.world.steps == k + 1, 'more than one step for one answer'
        assert face.steps[-1] == (t + STEP_NS, False)
    assert loop.world.emulator.sigma_command == 0.5
    assert not loop.rejected


def test_lockstep_stale_answer_ignored_future_one_rejected(make_loop):
    loop, face = make_loop(LockStep())
    face.answers.put(StepCommand(0, 0.2))
    wait_for(lambda: loop.world.steps == 1, what='the first step')
    face.answers.put(StepCommand(0, 1.0))               # answers the previous state: dropped
    time.sleep(0.1)
    assert loop.world.steps == 1 and not loop.rejected and not face.warnings
    face.answers.put(StepCommand(2 * STEP_NS, 1.0))     # answers no state yet: rejected
    wait_for(lambda: loop.rejected['step_command'] == 1, what='the future answer rejected')
    time.sleep(0.1)
    assert loop.world.steps == 1
    assert 'answers no state' in face.warnings[-1]
    face.answers.put(StepCommand(error='step_command: unknown names'))
    wait_for(lambda: loop.rejected['step_command'] == 2, what='the unreadable answer rejected')
    assert loop.world.emulator.sigma_command == pytest.approx(0.2)   # neither was applied
    face.answers.put(StepCommand(STEP_NS))              # no entries: a step holding the commands
    wait_for(lambda: loop.world.steps == 2, what='the second step')


def test_lockstep_repeats_the_waiting_state(make_loop, monkeypatch):
    monkeypatch.setattr('softhand_sim.emulator.sim_loop.LOCKSTEP_REPUBLISH', 0.1)
    loop, face = make_loop(LockStep())
    time.sleep(0.45)
    repeats = [s for s in face.steps if s == (0, True)]
    assert 3 <= len(repeats) <= 6, repeats
    assert face.diagnostics and face.diagnostics[-1].message == 'lock-step'


def test_bad_synergy_rejected_out_of_range_clamped(make_loop):
    loop, face = make_loop(RealTime(), paused=True)
    face.commands.put(('synergy', 0.4))
    assert loop.step()[0]
    assert loop.world.emulator.sigma_command == pytest.approx(0.4)
    face.commands.put(('synergy', math.nan))
    ok, message = loop.step()
    assert ok and message == f'stepped to t = {2 * STEP_NS * 1e-9:.3f} s'
    assert loop.rejected['synergy'] == 1 and 'synergy command is nan' in face.warnings[-1]
    assert loop.world.emulator.sigma_command == pytest.approx(0.4)   # the previous command stays
    face.commands.put(('synergy', 1.7))
    loop.step()
    assert loop.clamped['synergy'] == 1 and 'outside [0, 1]' in face.warnings[-1]
    assert loop.world.emulator.sigma_command == 1.0
    n = len(face.warnings)
    face.commands.put(('synergy', math.inf))            # counted, its warning throttled (same kind)
    loop.step()
    assert loop.rejected['synergy'] == 2 and len(face.warnings) == n
    values = loop.status().values
    assert values['rejected_commands'] == '2' and values['clamped_commands'] == '1'
    # a flood between two steps: every command is checked and counted, the newest valid one stands
    for k in range(50):
        face.commands.put(('synergy', math.nan if k % 2 else 0.01 * k))
    loop.step()
    assert loop.rejected['synergy'] == 2 + 25 and loop.world.emulator.sigma_command == pytest.approx(0.48)


def test_wrist_pose_cancels_a_waiting_twist(make_loop):
    loop, face = make_loop(RealTime(), paused=True)
    start = loop.world.emulator.base_pose()
    face.commands.put(('twist', TwistCommand((0.1, 0.0, 0.0), (0.0, 0.0, 0.0), 'world')))
    face.commands.put(('wrist_pose', PoseCommand(tuple(start.position + [0, 0, 0.05]),
                                                 tuple(start.quaternion), 'map')))
    loop.step()
    assert loop.rejected['wrist_pose'] == 1 and "frame 'map'" in face.warnings[-1]
    assert loop.world.twist_active                       # the rejected pose left the twist on
    face.commands.put(('twist', TwistCommand((0.1, 0.0, 0.0), (0.0, 0.0, 0.0), 'world')))
    face.commands.put(('wrist_pose', PoseCommand(tuple(start.position + [0, 0, 0.05]),
                                                 tuple(start.quaternion), 'world')))
    loop.step()
    assert not loop.world.twist_active and not loop.inbox.twist


def test_pause_stops_stepping_while_diagnostics_go_on(make_loop):
    loop, face = make_loop(RealTime())
    wait_for(lambda: loop.world.steps > 5, what='free running')
    assert loop.set_paused(True).startswith('paused at t = ')
    time.sleep(0.1)
    steps, n_diag = loop.world.steps, len(face.diagnostics)
    time.sleep(0.4)
    assert loop.world.steps == steps, 'stepped while paused'
    assert len(face.diagnostics) >= n_diag + 4
    assert face.diagnostics[-1].message == 'paused' and face.diagnostics[-1].values['paused'] == 'true'
    assert loop.set_paused(True).startswith('already paused')
    assert loop.set_paused(False).startswith('running')
    wait_for(lambda: loop.world.steps > steps + 5, what='running again')


def test_step_request_only_while_paused_and_reset_answered(make_loop):
    loop, face = make_loop(RealTime())
    ok, message = loop.step()
    assert not ok and 'only while paused' in message
    loop.set_paused(True)
    face.commands.put(('synergy', 0.9))
    loop.step()
    scenes = face.scenes
    loop.inbox.put_synergy(0.3)    # a command waiting at the reset is dropped with the old world
    ok, message = loop.reset()
    assert ok and message.startswith('reset: table scene, seed 2, t = '), message
    assert face.scenes == scenes + 1 and not loop.inbox.synergy
    assert loop.world.emulator.sigma_command == 0.0
    loop.seed = 5                                        # the seed parameter changed
    assert loop.reset()[1].startswith('reset: table scene, seed 5') and loop.world.seed == 5


def test_real_time_never_runs_ahead_of_the_wall_clock(make_loop):
    loop, face = make_loop(RealTime(), real_time_factor=1.0)
    wait_for(lambda: loop.world.steps > 0, what='the first step')
    t0, s0 = time.monotonic(), loop.world.steps
    time.sleep(0.5)
    rate = (loop.world.steps - s0) * loop.world.control_dt / (time.monotonic() - t0)
    assert rate < 1.1, rate
    assert face.diagnostics[-1].values['real_time_factor_target'] == '1'


def test_blown_up_step_resets_the_world_and_reports(make_loop):
    loop, face = make_loop(RealTime())
    wait_for(lambda: loop.world.steps > 20, what='free running')
    loop.set_paused(True)
    start = loop.world.scene.object_poses[0]
    world = loop.world
    time.sleep(0.1)   # the loop thread is out of its last step: the test may touch the engine
    # a real blow-up: an object thrown at 1e6 m/s (the world checks its state every 10 steps)
    p.resetBaseVelocity(world.bodies.object_bodies[0], [1e6, 0, 0], [0, 0, 0], physicsClientId=world.cid)
    loop.set_paused(False)
    wait_for(lambda: loop.explosions, 20, 'the blow-up detected')
    loop.set_paused(True)
    assert loop.explosions == 1
    assert 'flew to' in loop.last_explosion or 'exploded' in loop.last_explosion
    assert 'simulation exploded' in face.errors[0]
    wait_for(lambda: face.diagnostics[-1].level == 'error', 10, 'the explosion on the diagnostics')
    assert face.diagnostics[-1].values['explosions'] == '1'
    assert face.diagnostics[-1].message.startswith('exploded and reset: t = ')
    assert np.linalg.norm(world.object_poses()[0].position - start.position) < 0.05


def test_lockstep_loop_is_bit_for_bit_a_direct_world_drive(make_loop):
    """300 lock-step answers through the loop end in exactly the state of the same commands given to a
    SimWorld directly."""
    n = 300
    loop, face = make_loop(LockStep())
    start = loop.world.start_pose

    def commands(k):
        sigma = min(1.2, k / 200.0)                      # past 1: clamped, as the loop clamps it
        wrist = None
        if k % 50 == 0:   # a new wrist target every 0.5 s, a few cm from the start
            offset = np.array([0.01, -0.01, 0.02]) * (k // 50)
            wrist = (tuple(start.position + offset), tuple(start.quaternion))
        return sigma, wrist

    for k in range(n):
        t = k * STEP_NS
        wait_for(lambda t=t: face.steps and face.steps[-1][0] == t, what=f'the state at step {k}')
        sigma, wrist = commands(k)
        face.answers.put(StepCommand(t, sigma, wrist, 'world'))
    wait_for(lambda: loop.world.steps == n, what='the last step')
    time.sleep(0.05)
    assert loop.world.steps == n and not loop.rejected
    via_loop = (loop.world.emulator.joint_state(), [q.as_list() for q in loop.world.object_poses()],
                loop.world.emulator.base_pose().as_list())

    direct = SimWorld(scene='table', seed=2)
    try:
        for k in range(n):
            sigma, wrist = commands(k)
            direct.command_synergy(check_synergy(sigma)[0])
            if wrist is not None:
                direct.command_wrist_pose(check_pose(*wrist, 'world', direct.workspace)[0])
            direct.step()
        got = (direct.emulator.joint_state(), [q.as_list() for q in direct.object_poses()],
               direct.emulator.base_pose().as_list())
    finally:
        direct.close()
    names, q, dq, eff = via_loop[0]
    names2, q2, dq2, eff2 = got[0]
    assert names == names2
    assert [list(q), list(dq), list(eff)] == [list(q2), list(dq2), list(eff2)]   # exactly
    assert via_loop[1:] == got[1:]
    assert max(q) > 0.3                                                           # the hand closed
    assert math.dist(via_loop[2][:3], start.position) > 0.03                      # and moved
