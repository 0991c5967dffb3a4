"""task_node as a real process over DDS; the test plays the simulator's and the planner's endpoints."""

import json
import os
import subprocess
import sys
import time

import pytest

rclpy = pytest.importorskip('rclpy')

from geometry_msgs.msg import PoseArray, PoseStamped  # noqa: E402
from nav_msgs.srv import GetPlan  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float64, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from softhand_sim.poses import Pose  # noqa: E402
from softhand_sim.world.scenes import H_FORWARD  # noqa: E402
from softhand_task.ros.task_node import LATCHED, pose_from_msg, pose_to_msg  # noqa: E402

pytestmark = pytest.mark.ros
SOAP = Pose((0.95, 0.0, 0.53))   # the fake scene's one object


class FakeSimAndPlanner:
    """Publishes /clock, wrist_pose, a one-object scene and its object_poses; serves filter_grasps with a
    fixed answer."""

    def __init__(self, grasps=(), serve=True):
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.node = Node('fake_world', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        n = self.node
        self.clock_pub = n.create_publisher(Clock, '/clock', 10)
        self.wrist_pub = n.create_publisher(PoseStamped, 'wrist_pose', 10)
        self.scene_pub = n.create_publisher(MarkerArray, 'scene', 10)
        self.poses_pub = n.create_publisher(PoseArray, 'object_poses', 10)
        self.states = []
        self.commands = []
        self.synergy = []
        self.requests = []
        n.create_subscription(String, 'state', lambda m: self.states.append(m.data), LATCHED)
        n.create_subscription(PoseStamped, 'wrist_pose_command', lambda m: self.commands.append(m), 10)
        n.create_subscription(Float64, 'synergy_command', lambda m: self.synergy.append(m.data), 10)
        self.grasps = list(grasps)
        if serve:
            n.create_service(GetPlan, 'filter_grasps', self._plan)
        self.start = n.create_client(Trigger, 'start')
        self.t = 0.0
        self.wrist = Pose((0.0, 0.0, 0.65), H_FORWARD)

    def _plan(self, req, res):
        self.requests.append((req.goal.header.frame_id, pose_from_msg(req.goal.pose)))
        for g in self.grasps:
            ps = PoseStamped()
            ps.header.frame_id = 'world'
            pose_to_msg(g, ps.pose)
            res.plan.poses.append(ps)
        return res

    def publish_scene(self, stamp_ns=None):
        """The scene markers (the object's id) and object_poses, stamped stamp_ns (default: now)."""
        sec, ns = divmod(int(round(self.t * 1e9)) if stamp_ns is None else stamp_ns, 1_000_000_000)
        m = Marker(ns='objects', id=0, text='soap', type=Marker.CUBE, action=Marker.ADD)
        m.header.frame_id = 'world'
        m.header.stamp.sec, m.header.stamp.nanosec = sec, ns
        pose_to_msg(SOAP, m.pose)
        self.scene_pub.publish(MarkerArray(markers=[m]))
        arr = PoseArray(poses=[pose_to_msg(SOAP)])
        arr.header.frame_id = 'world'
        arr.header.stamp.sec, arr.header.stamp.nanosec = sec, ns
        self.poses_pub.publish(arr)

    def spin(self, seconds, advance=True):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if advance and int(self.t * 100) % 10 == 0:
                self.publish_scene()
            if advance:
                self.t += 0.01
                msg = Clock()
                msg.clock.sec, msg.clock.nanosec = int(self.t), int((self.t % 1.0) * 1e9)
                self.clock_pub.publish(msg)
                w = PoseStamped()
                w.header.frame_id = 'world'
                pose_to_msg(self.wrist, w.pose)
                self.wrist_pub.publish(w)
            self.ex.spin_once(timeout_sec=0.01)

    def publish_state(self, t_ns):
        """One lock-step state stamped t_ns: /clock, the scene and object poses, the wrist pose last."""
        sec, ns = divmod(t_ns, 1_000_000_000)
        c = Clock()
        c.clock.sec, c.clock.nanosec = sec, ns
        self.clock_pub.publish(c)
        w = PoseStamped()
        w.header.frame_id = 'world'
        w.header.stamp.sec, w.header.stamp.nanosec = sec, ns
        pose_to_msg(self.wrist, w.pose)
        self.publish_scene(t_ns)
        self.wrist_pub.publish(w)

    def spin_until(self, done, timeout):
        """Spin (advancing the clock) until done() or timeout s of wall time: a bound for a dead peer,
        never the expected duration (the node may start slowly on a loaded machine)."""
        end = time.monotonic() + timeout
        while not done() and time.monotonic() < end:
            self.spin(0.1)
        return done()

    def call_start(self, timeout=10.0):
        assert self.start.wait_for_service(timeout_sec=timeout), 'task_node start service missing'
        fut = self.start.call_async(Trigger.Request())
        end = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)
        assert fut.done(), 'no reply from start'
        return fut.result()

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def _task_node(tmp_path, **params):
    # the fake world is no physical scene: nothing to rehearse in (rehearsal has its own tests)
    params.setdefault('rehearse', 0)
    args = [sys.executable, '-m', 'softhand_task.ros.task_node', '--ros-args', '-p', 'use_sim_time:=true',
            '-p', f'summary_path:={tmp_path / "summary.json"}']
    for k, v in params.items():
        args += ['-p', f'{k}:={v}']
    log = open(tmp_path / 'task.log', 'w+b')
    # the package may be used from the source tree (root conftest) or from the colcon install
    env = {**os.environ, 'PYTHONPATH': os.pathsep.join(p for p in sys.path if p)}
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            env=env), log


def _stop(proc, log):
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    log.seek(0)
    return log.read().decode(errors='replace')


def _wait_exit(world, proc, timeout):
    end = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < end:
        world.spin(0.1)
    return proc.poll()


@pytest.fixture
def world():
    w = FakeSimAndPlanner()
    yield w
    w.close()


def test_waits_latched_state_then_no_feasible_grasp_ends_cleanly(world, tmp_path):
    proc, log = _task_node(tmp_path, sim_timeout=5.0)
    try:
        world.publish_scene()
        end = time.monotonic() + 20.0
        while not world.states and time.monotonic() < end:
            world.spin(0.1)
        assert world.states and world.states[-1] == 'wait', _stop(proc, log)
        res = world.call_start()
        assert res.success, res.message
        rc = _wait_exit(world, proc, 30.0)
        assert rc == 0, _stop(proc, log)
        assert world.requests and world.requests[0][0] == 'soap'
        assert world.requests[0][1].position == pytest.approx([0.95, 0.0, 0.53])
        s = json.loads((tmp_path / 'summary.json').read_text())
        assert s['state'] == 'done' and s['score'] == 0
        assert 'no feasible grasp' in s['reason']
        assert any(x.startswith('done: no feasible grasp') for x in world.states)
    finally:
        out = _stop(proc, log)
    assert 'Traceback' not in out


def test_without_a_simulator_it_fails_within_its_timeout(world, tmp_path):
    proc, log = _task_node(tmp_path, sim_timeout=2.0, autostart='true')
    try:
        t0 = time.monotonic()
        end = time.monotonic() + 30.0
        while proc.poll() is None and time.monotonic() < end:
            world.spin(0.1, advance=False)
        rc = proc.poll()
        assert rc == 1, _stop(proc, log)
        assert time.monotonic() - t0 < 20.0
        assert any('failed: no objects in the scene' in x for x in world.states)
    finally:
        _stop(proc, log)


def test_moves_toward_the_grasp(world, tmp_path):
    grasp = Pose((0.92, 0.0, 0.53), H_FORWARD)
    world.grasps = [grasp]
    proc, log = _task_node(tmp_path, autostart='true', planner_timeout=10.0, planner_retries=1)
    try:
        world.publish_scene()
        # the hand is commanded toward the safe pose in front of the shelf, palm facing +x
        # every tick publishes both commands, but they arrive on two topics: wait for both
        assert world.spin_until(lambda: world.commands and world.synergy and 'parking' in world.states,
                                60.0), _stop(proc, log)
        assert world.synergy[-1] == pytest.approx(0.0)
        assert any(x == 'parking' for x in world.states)
    finally:
        _stop(proc, log)


def test_without_a_planner_it_retries_then_fails_cleanly(tmp_path):
    world = FakeSimAndPlanner(serve=False)
    # autostart waits planner_timeout for the planner's service, then the requests fail and are retried
    proc, log = _task_node(tmp_path, autostart='true', planner_retries=2, planner_timeout=5.0)
    try:
        world.publish_scene()
        t0 = time.monotonic()
        rc = _wait_exit(world, proc, 40.0)
        assert rc == 1, _stop(proc, log)
        assert time.monotonic() - t0 < 30.0
        assert any('failed: planner failed 3 times for soap' in x for x in world.states)
    finally:
        _stop(proc, log)
        world.close()


def test_lockstep_answers_each_state_once_resends_a_lost_answer_and_waits_for_the_planner(tmp_path):
    """task_node lockstep against a fake lock-step simulator: one step_command per state, stamped with
    it; a state shown again (its answer lost) is answered again; no answer while a planner request is
    out (the fake planner answers late), so the world waits for it."""
    import threading

    from sensor_msgs.msg import JointState

    from softhand_sim.ros.common import parse_step_command

    world = FakeSimAndPlanner(grasps=[Pose((0.92, 0.0, 0.53), H_FORWARD)], serve=False)
    answers = []
    world.node.create_subscription(JointState, 'step_command',
                                   lambda m: answers.append((time.monotonic(), m)), 10)
    # a slow planner on its own node and thread: 1 s per reply
    planner = Node('slow_planner', context=world.ctx)
    calls = []

    def slow(req, res):
        t0 = time.monotonic()
        time.sleep(1.0)
        calls.append((t0, time.monotonic()))
        return world._plan(req, res)
    planner.create_service(GetPlan, 'filter_grasps', slow)
    pex = SingleThreadedExecutor(context=world.ctx)
    pex.add_node(planner)
    threading.Thread(target=pex.spin, daemon=True).start()

    publish = world.publish_state

    proc, log = _task_node(tmp_path, autostart='true', lockstep='true')
    try:
        t, step, stamps, dropped, got = 0, 10_000_000, [], False, []
        end = time.monotonic() + 60.0
        last_pub = 0.0
        while len(stamps) < 300 and time.monotonic() < end:
            now = time.monotonic()
            if now - last_pub > 0.5:          # as sim_node: the state again while it waits
                publish(t)
                last_pub = now
            world.ex.spin_once(timeout_sec=0.005)
            while answers:
                received, a = answers.pop(0)
                got.append(received)
                stamp, sigma, wrist = parse_step_command(a)
                if stamp != t:
                    continue                  # stale (a duplicate): dropped as sim_node does
                if len(stamps) == 20 and not dropped:
                    dropped = True            # lose this answer: the state must be answered again
                    continue
                stamps.append(stamp)
                if wrist is not None:
                    world.wrist = Pose(*wrist)
                t += step
                publish(t)
                last_pub = time.monotonic()
        assert len(stamps) == 300, _stop(proc, log)
        assert stamps == [k * step for k in range(300)]          # every state answered once, in order
        assert calls, 'the planner was never asked'
        for asked, replied in calls:     # the world waited: no answer while the planner worked
            assert not [r for r in got if asked + 0.05 < r < replied], (asked, replied)
    finally:
        _stop(proc, log)
        pex.shutdown()
        planner.destroy_node()
        world.close()


@pytest.mark.parametrize('after', ['dead', 'restarted'])
def test_lockstep_a_lost_simulator_ends_the_run(tmp_path, after):
    """kill -9 of a lock-step simulator: task_node sent its last answer again every 0.25 s and counted
    that as progress, and ignored the states of a new simulator (older than the one answered), so it
    waited in parking for ever. Now a dead one ends the run after sim_timeout, counted from the last
    new state, and a new one (its clock went back) ends it as a reset."""
    from sensor_msgs.msg import JointState

    from softhand_sim.ros.common import parse_step_command

    world = FakeSimAndPlanner(grasps=[Pose((0.92, 0.0, 0.53), H_FORWARD)])
    answers = []
    world.node.create_subscription(JointState, 'step_command', answers.append, 10)

    publish = world.publish_state

    proc, log = _task_node(tmp_path, autostart='true', lockstep='true', sim_timeout=3.0)
    try:
        t, step, answered, last_pub = 0, 10_000_000, 0, 0.0
        end = time.monotonic() + 60.0
        while answered < 50 and time.monotonic() < end:     # a live simulator, 50 states
            if time.monotonic() - last_pub > 0.5:
                publish(t)
                last_pub = time.monotonic()
            world.ex.spin_once(timeout_sec=0.005)
            while answers:
                if parse_step_command(answers.pop(0))[0] == t:
                    answered += 1
                    t += step
                    publish(t)
                    last_pub = time.monotonic()
        assert answered == 50, _stop(proc, log)
        end, last_pub = time.monotonic() + 40.0, 0.0
        while proc.poll() is None and time.monotonic() < end:
            if after == 'restarted' and time.monotonic() - last_pub > 0.5:
                publish(0)                                    # a new simulator waits for its first answer
                last_pub = time.monotonic()
            world.spin(0.05, advance=False)                   # a dead one publishes nothing
        assert proc.poll() == 1, _stop(proc, log)
        why = 'no state from the simulator' if after == 'dead' else 'simulator reset'
        assert any(why in x for x in world.states), world.states[-3:]
    finally:
        _stop(proc, log)
        world.close()
