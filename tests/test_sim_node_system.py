"""sim_node as a separate process (`python -m softhand_sim.ros.sim_node`), checked over real DDS."""

from __future__ import annotations

import contextlib
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool, Trigger

from harness import RESEND, Probe
from softhand_sim.benchmarks.teleop_bench import FLOOD_SCRIPT, FLOOD_SYNERGY
from softhand_sim.hand import hand_urdf_path
from softhand_sim.hand.model import load_hand_model
from softhand_sim.poses import Pose
from softhand_sim.ros.domain import stop_process
from softhand_sim.world.scenes import build_scene

ROOT = pathlib.Path(__file__).resolve().parent.parent
BEST_EFFORT = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
STEP_NS = 10_000_000
SYNERGY = 'soft_hand_synergy_joint'

pytestmark = [pytest.mark.ros]


def _env():
    env = os.environ.copy()
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT / 'src' / 'softhand_sim'), env.get('PYTHONPATH', '')])
    return env


@contextlib.contextmanager
def sim_process(**params):
    """Start `python -m softhand_sim.ros.sim_node` with parameters; SIGINT it at the end."""
    cmd = [sys.executable, '-m', 'softhand_sim.ros.sim_node', '--ros-args']
    for k, v in {'camera_rate': 0.0, **params}.items():
        cmd += ['-p', f'{k}:={v}']
    log = tempfile.NamedTemporaryFile('w+b', prefix='sim_node-', suffix='.log', delete=False)
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=_env())

    def output():
        log.flush()
        return pathlib.Path(log.name).read_text(errors='replace')

    proc.output = output
    ok = False
    try:
        yield proc
        ok = True
    finally:
        stop_process(proc)
        if not ok:
            print(f'--- sim_node output ---\n{output()[-6000:]}')


class Recorder:
    """Keeps every message of a topic (bounded list)."""

    def __init__(self, probe, msg_type, topic, qos=RELIABLE, limit=20000):
        self.msgs = []
        self.limit = limit
        probe.node.create_subscription(msg_type, topic, self._on, qos)

    def _on(self, msg):
        self.msgs.append(msg)
        if len(self.msgs) > self.limit:
            del self.msgs[: self.limit // 2]

    def __len__(self):
        return len(self.msgs)

    @property
    def last(self):
        return self.msgs[-1] if self.msgs else None


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _joints(msg: JointState) -> dict:
    return dict(zip(msg.name, msg.position))


def _pose(msg: PoseStamped) -> Pose:
    p, q = msg.pose.position, msg.pose.orientation
    return Pose((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


def _pose_cmd(probe, pub, position, quaternion, frame='world'):
    m = PoseStamped()
    m.header.frame_id = frame
    m.pose.position.x, m.pose.position.y, m.pose.position.z = position
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = quaternion
    pub.publish(m)


def _wait_connected(probe, pub, timeout=20.0):
    probe.wait_for(lambda: pub.get_subscription_count() > 0, timeout, f'a subscriber on {pub.topic_name}')


@pytest.fixture
def probe():
    p = Probe('sim_system_probe')
    yield p
    p.close()


@pytest.mark.slow
def test_synergy_wrist_clock_pause_step_reset(probe):
    seed = 3
    with sim_process(real_time_factor=0.0, seed=seed, scene='basket') as proc:
        node = probe.node
        js = Recorder(probe, JointState, '/joint_states')
        clock = Recorder(probe, Clock, '/clock', BEST_EFFORT)
        wrist = Recorder(probe, PoseStamped, '/wrist_pose')
        objs = Recorder(probe, PoseArray, '/object_poses')
        desc = Recorder(probe, String, '/robot_description', LATCHED)
        # a node on sim time, as the task node runs
        simtime = Node('simtime_probe', context=probe.context,
                       parameter_overrides=[Parameter('use_sim_time', value=True)])
        probe.executor.add_node(simtime)
        syn_pub = node.create_publisher(Float64, '/synergy_command', 10)
        pose_pub = node.create_publisher(PoseStamped, '/wrist_pose_command', 10)
        pause = node.create_client(SetBool, '/pause')
        step = node.create_client(Trigger, '/step')
        reset = node.create_client(Trigger, '/reset')
        probe.wait_for(lambda: len(js) > 5 and len(wrist) > 5 and len(desc) and len(objs), 60,
                       'first messages')
        assert proc.poll() is None
        assert '<robot' in desc.last.data and SYNERGY in desc.last.data
        model = load_hand_model(hand_urdf_path('softhand'))

        # every joint incl. the synergy; stamps are sim time on the 10 ms grid, as /clock
        names = set(js.last.name)
        assert SYNERGY in names and set(model.underactuated) <= names and set(model.matched) <= names
        probe.spin_for(0.5)
        stamps = [_ns(m.clock) for m in clock.msgs[-50:]]
        assert all(s % STEP_NS == 0 for s in stamps)
        assert sum(b - a == STEP_NS for a, b in zip(stamps, stamps[1:])) >= 0.9 * (len(stamps) - 1)
        clock_set = {_ns(m.clock) for m in clock.msgs}
        js_stamps = [_ns(m.header.stamp) for m in js.msgs[-30:]]
        assert all(s % STEP_NS == 0 for s in js_stamps) and js_stamps == sorted(set(js_stamps))
        # /clock is best effort: a busy machine may drop some, never most
        assert sum(s in clock_set for s in js_stamps) >= len(js_stamps) // 2

        # synergy 0 -> 1: the free closure q_rest + D sigma the model predicts
        _wait_connected(probe, syn_pub)
        probe.publish_until(syn_pub, Float64(data=1.0), lambda: _joints(js.last)[SYNERGY] > 0.995, 30,
                            'the synergy joint at 1')
        probe.spin_for(1.5)
        q = _joints(js.last)
        expected = model.free_closure(1.0)
        worst = max(abs(q[n] - v) for n, v in expected.items())
        assert worst < 0.05, {n: (round(q[n], 3), round(v, 3)) for n, v in expected.items()}
        assert q['soft_hand_index_inner_joint'] > 0.5

        # a wrist pose command moves the palm there
        start = _pose(wrist.last)
        target = Pose(start.position + [0.05, -0.04, 0.06], start.quaternion)
        _wait_connected(probe, pose_pub)
        _pose_cmd(probe, pose_pub, target.position.tolist(), target.quaternion.tolist())
        probe.wait_for(lambda: math.dist(_pose(wrist.last).position, target.position) < 0.003, 30,
                       'the palm at the commanded pose')
        assert _pose(wrist.last).rotation() == pytest.approx(target.rotation(), abs=0.02)

        # pause: /clock stops; step: exactly one control step
        assert probe.call(pause, SetBool.Request(data=True), resend=RESEND).success   # idempotent
        probe.spin_for(0.3)
        n_clock, n_js = len(clock), len(js)
        probe.spin_for(0.6)
        assert len(clock) == n_clock and len(js) == n_js, 'the simulation ran while paused'
        t_paused = _ns(clock.last.clock)
        res = probe.call(step, Trigger.Request())
        assert res.success, res.message
        probe.wait_for(lambda: len(clock) > n_clock and len(js) > n_js, 5, 'the stepped messages')
        probe.spin_for(0.3)
        assert [_ns(m.clock) for m in clock.msgs[n_clock:]] == [t_paused + STEP_NS]
        assert len(js) == n_js + 1 and _ns(js.last.header.stamp) == t_paused + STEP_NS
        assert simtime.get_clock().now().nanoseconds == t_paused + STEP_NS   # sim-time nodes follow exactly

        # reset (paused) restores the initial state with the same seed; the same steps replay identically
        def run_after_reset(k):
            assert probe.call(reset, Trigger.Request(), resend=RESEND).success   # paused: idempotent
            n0, m0 = len(js), len(objs)
            for _ in range(k):
                assert probe.call(step, Trigger.Request()).success
            probe.wait_for(lambda: len(js) >= n0 + k, 10, 'stepped joint states')
            probe.spin_for(0.2)
            return js.msgs[n0:], objs.msgs[m0:], _pose(wrist.last)

        js1, objs1, palm1 = run_after_reset(6)
        js2, objs2, palm2 = run_after_reset(6)
        assert [list(m.position) for m in js1] == [list(m.position) for m in js2]
        assert [[(p.position.x, p.position.y, p.position.z) for p in m.poses] for m in objs1] == \
               [[(p.position.x, p.position.y, p.position.z) for p in m.poses] for m in objs2]
        assert palm1.position.tolist() == palm2.position.tolist()
        assert abs(_joints(js1[-1])[SYNERGY]) < 1e-3            # the hand is open again
        scene = build_scene('basket', seed=seed)
        assert math.dist(palm1.position, start.position) < 0.003  # back at the start pose
        for got, want in zip(objs1[0].poses, scene.object_poses):
            assert math.dist((got.position.x, got.position.y, got.position.z), want.position) < 0.005
        assert probe.call(pause, SetBool.Request(data=False), resend=RESEND).success
        n_clock = len(clock)
        probe.wait_for(lambda: len(clock) > n_clock + 10, 10, '/clock running again')
        assert proc.poll() is None


@pytest.mark.slow
def test_stock_ros_tools_drive_and_see_the_hand(probe):
    """cmd_vel (geometry_msgs/Twist in the hand's base frame, what teleop_twist_keyboard sends) moves the
    hand; every camera image comes with a camera_info of the same stamp on an optical frame; no frame is
    rendered while nobody subscribes to the camera."""
    from geometry_msgs.msg import Twist
    from sensor_msgs.msg import CameraInfo, Image

    with sim_process(real_time_factor=1.0, scene='table', gui='false', camera_rate=5.0):
        wrist = Recorder(probe, PoseStamped, '/wrist_pose')
        diag = Recorder(probe, DiagnosticArray, '/diagnostics')
        probe.wait_for(lambda: len(diag) >= 2, 60, 'diagnostics')
        assert _diag(diag.last)['camera frames'] == '0'   # 5 Hz for a second and more, nobody watching
        images = Recorder(probe, Image, '/camera/image_raw', BEST_EFFORT)
        infos = Recorder(probe, CameraInfo, '/camera/camera_info', BEST_EFFORT)
        probe.wait_for(lambda: len(wrist) > 5 and len(images) >= 2 and len(infos) >= 2, 60, 'first messages')
        img = images.msgs[-1]
        info = next(m for m in reversed(infos.msgs) if m.header.stamp == img.header.stamp)
        assert img.header.frame_id == info.header.frame_id == 'camera_optical_frame'
        assert (info.width, info.height) == (img.width, img.height) == (320, 240)
        assert info.k[0] == info.k[4] == pytest.approx(120.0 / math.tan(math.radians(30.0)))
        assert (info.k[2], info.k[5]) == (160.0, 120.0) and info.distortion_model == 'plumb_bob'
        start = _pose(wrist.last)
        pub = probe.node.create_publisher(Twist, '/cmd_vel', 10)
        _wait_connected(probe, pub)
        cmd = Twist()
        cmd.linear.z = 0.05                       # along the palm's z (the hand's base frame)
        t0, end = _ns(wrist.last.header.stamp), time.monotonic() + 120.0
        while _ns(wrist.last.header.stamp) - t0 < 1e9 and time.monotonic() < end:   # 1 s of sim time,
            pub.publish(cmd)                      # however slowly a loaded machine runs it
            probe.spin_for(0.05)
        probe.spin_for(0.3)
        moved = _pose(wrist.last).position - start.position
        along = float(moved @ start.rotation()[:, 2])
        assert 0.02 < along and float(math.dist(moved, along * start.rotation()[:, 2])) < 0.01, moved


def test_bad_input_never_stops_the_simulation(probe):
    with sim_process(real_time_factor=1.0, scene='basket') as proc:
        node = probe.node
        js = Recorder(probe, JointState, '/joint_states')
        wrist = Recorder(probe, PoseStamped, '/wrist_pose')
        diag = Recorder(probe, DiagnosticArray, '/diagnostics')
        syn_pub = node.create_publisher(Float64, '/synergy_command', 10)
        pose_pub = node.create_publisher(PoseStamped, '/wrist_pose_command', 10)
        twist_pub = node.create_publisher(TwistStamped, '/wrist_twist_command', 10)
        probe.wait_for(lambda: len(js) > 5 and len(wrist) > 5, 60, 'first messages')
        for pub in (syn_pub, pose_pub, twist_pub):
            _wait_connected(probe, pub)

        def still_publishing():
            n = len(js)
            probe.wait_for(lambda: len(js) > n + 5, 5, 'joint_states after a bad command')
            assert proc.poll() is None

        def synergy():
            return _joints(js.last)[SYNERGY]

        for bad in (math.nan, math.inf, -math.inf):
            syn_pub.publish(Float64(data=bad))
            still_publishing()
        assert synergy() == pytest.approx(0.0, abs=1e-3)     # rejected: the previous command (0) stays
        probe.publish_until(syn_pub, Float64(data=7.0), lambda: synergy() > 0.995, 10,   # clamped to 1
                            'the clamped synergy')
        probe.publish_until(syn_pub, Float64(data=-3.0), lambda: synergy() < 0.005, 10,  # clamped to 0
                            'the synergy clamped to 0')

        start = _pose(wrist.last)
        q = start.quaternion.tolist()
        for position, quat, frame in (([math.nan, 0.0, 0.5], q, 'world'),
                                      (start.position.tolist(), [0.0, 0.0, 0.0, 0.0], 'world'),
                                      (start.position.tolist(), [math.nan, 0.0, 0.0, 1.0], 'world'),
                                      ((start.position + 0.1).tolist(), q, 'palm_link'),
                                      ((start.position + 0.1).tolist(), q, 'map')):
            _pose_cmd(probe, pose_pub, position, quat, frame)
            still_publishing()
        probe.spin_for(0.3)
        assert math.dist(_pose(wrist.last).position, start.position) < 0.002   # all rejected: no motion

        # non-unit quaternion: normalised and used
        target = start.position + [0.0, 0.03, 0.0]
        _pose_cmd(probe, pose_pub, target.tolist(), [3 * x for x in q])
        probe.wait_for(lambda: math.dist(_pose(wrist.last).position, target) < 0.003, 10,
                       'the normalised pose')
        # outside the workspace: clamped into it (z max 1.5 m)
        _pose_cmd(probe, pose_pub, [start.position[0], start.position[1], 40.0], q)
        probe.wait_for(lambda: abs(_pose(wrist.last).position[2] - 1.5) < 0.005, 20, 'the clamped pose')

        # twists: non-finite and wrong frames rejected, too fast scaled down
        tw = TwistStamped()
        tw.header.frame_id = 'world'
        tw.twist.linear.x = math.nan
        twist_pub.publish(tw)
        still_publishing()
        tw = TwistStamped()
        tw.header.frame_id = 'base_footprint'
        tw.twist.linear.z = -0.2
        twist_pub.publish(tw)
        still_publishing()
        z = _pose(wrist.last).position[2]
        tw = TwistStamped()
        tw.header.frame_id = 'world'
        tw.twist.linear.z = -1000.0          # scaled to max_linear_speed 0.5 m/s, stops after twist_timeout
        twist_pub.publish(tw)
        probe.spin_for(1.5)
        dz = z - _pose(wrist.last).position[2]
        assert 0.05 < dz < 0.5, dz
        still_publishing()

        probe.wait_for(lambda: diag.last and int(_diag(diag.last)['rejected_commands']) >= 10, 5,
                       'the rejections counted in diagnostics')
        d = _diag(diag.last)
        assert int(d['clamped_commands']) >= 3 and d['explosions'] == '0'
        out = proc.output()
        for text in ('synergy command is nan', 'zero quaternion', "frame 'palm_link'", "frame 'map'",
                     'not finite', 'outside the workspace', 'outside [0, 1]', 'normalised',
                     "frame 'base_footprint'", 'scaled down'):
            assert text in out, f'no warning naming {text!r}'
        assert proc.poll() is None


def _diag(msg: DiagnosticArray) -> dict:
    return {kv.key: kv.value for kv in msg.status[0].values}




def _thread_cpu(pid: int) -> dict:
    """CPU seconds (user + system) of every thread of a process, by thread id (Linux /proc)."""
    out = {}
    for task in pathlib.Path(f'/proc/{pid}/task').iterdir():
        try:
            fields = (task / 'stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        out[int(task.name)] = (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    return out


def _window(probe, clock, pid, seconds):
    """(sim rate = sim s per wall s, per-thread CPU s per sim s) over a window."""
    probe.spin_for(0.2)
    s0, w0, c0 = _ns(clock.last.clock), time.monotonic(), _thread_cpu(pid)
    probe.spin_for(seconds)
    sim = (_ns(clock.last.clock) - s0) * 1e-9
    c1 = _thread_cpu(pid)
    return sim / (time.monotonic() - w0), {t: (c1[t] - c0.get(t, 0.0)) / sim for t in c1}


@pytest.mark.slow
@pytest.mark.parametrize('rtf', [0.0, 1.0])
def test_command_flood_does_not_slow_the_simulation(probe, rtf):
    """1 kHz of synergy commands from another process add no executor work to sim_node.

    Commands are taken by the physics loop itself, once per control step: under the flood the
    executor (main) thread stays idle (< 5 % CPU per simulated second, where a wake-up per message
    would take several times that), the simulation goes on, and the flood's command is the one that
    stands. What the flood costs the physics, against the same flood on a topic nobody takes, is a
    speed figure and depends on the machine's load: ``./softhand bench teleop`` and ``bench fuzz``
    measure it side by side (flood_vs_control), and it is not asserted here.
    """
    with sim_process(real_time_factor=rtf, scene='basket') as proc:
        clock = Recorder(probe, Clock, '/clock', BEST_EFFORT)
        states = Recorder(probe, JointState, '/joint_states')
        probe.wait_for(lambda: len(clock) > 20 and _ns(clock.last.clock) > 3e9, 60, '3 s of sim time')
        flood = subprocess.Popen([sys.executable, '-c', FLOOD_SCRIPT, '1000', '4.0', '/synergy_command'],
                                 env=_env(), stdout=subprocess.PIPE, text=True)
        probe.spin_for(1.0)
        rate, cpu = _window(probe, clock, proc.pid, 2.5)
        sent, took = map(float, flood.communicate(timeout=30)[0].split())
        assert sent / took > 600, f'the flood reached only {sent / took:.0f} Hz'
        assert proc.poll() is None
        print(f'real_time_factor {rtf}, load {os.getloadavg()[0]:.1f}: sim rate {rate:.3f} under the flood')
        assert rate > 0.0, 'the simulation stopped under the flood'
        assert cpu.get(proc.pid, 0.0) < 0.05, \
            f'the executor thread used {cpu[proc.pid]:.3f} CPU s per sim s during the flood'
        probe.spin_for(0.5)
        synergy = _joints(states.last)[SYNERGY]
        assert synergy == pytest.approx(FLOOD_SYNERGY, abs=0.02), 'the flood\'s command does not stand'


@pytest.mark.slow
def test_lockstep_steps_once_per_answer_and_replays_identically(probe):
    """sim_node lockstep: no step without a step_command answering the last state, exactly one per
    answer (stale and future stamps do nothing), its synergy and wrist pose applied; the same answers
    after the same seed give the same states."""
    from softhand_sim.ros.common import step_command

    def run(seed):
        with sim_process(scene='shelf', seed=seed, lockstep=True, real_time_factor=1.0) as proc:
            js = Recorder(probe, JointState, '/joint_states')
            wrist = Recorder(probe, PoseStamped, '/wrist_pose')
            diag = Recorder(probe, DiagnosticArray, '/diagnostics')
            pub = probe.node.create_publisher(JointState, '/step_command', 10)
            first = probe.wait_for(lambda: wrist.last, 60, 'the first state')
            t0 = _ns(first.header.stamp)
            _wait_connected(probe, pub)
            probe.spin_for(1.2)                 # the state is published again, never advanced
            assert {_ns(m.header.stamp) for m in wrist.msgs} == {t0}, 'stepped without an answer'
            assert len(wrist) >= 2, 'a waiting lock-step simulator repeats its state'
            start = _pose(first)
            target = Pose(start.position + [0.03, 0.0, 0.02], start.quaternion)
            for k in range(40):
                t = _ns(wrist.last.header.stamp)
                assert t == t0 + k * STEP_NS
                if k == 5:   # a stale and a future answer are no answers
                    pub.publish(step_command(t - STEP_NS, 1.0))
                    pub.publish(step_command(t + STEP_NS, 1.0))
                    probe.spin_for(0.3)
                    assert _ns(wrist.last.header.stamp) == t
                n = len(wrist)
                pub.publish(step_command(t, 0.8, target))
                probe.wait_for(lambda n=n, t=t: len(wrist) > n and _ns(wrist.last.header.stamp) > t, 10,
                               'one step')
                assert _ns(wrist.last.header.stamp) == t + STEP_NS
            probe.spin_for(0.3)
            assert _ns(wrist.last.header.stamp) == t0 + 40 * STEP_NS
            assert _joints(js.last)[SYNERGY] > 0.3                        # the answers' synergy
            assert math.dist(_pose(wrist.last).position, start.position) > 0.01   # and wrist target
            probe.wait_for(lambda: any(v.key == 'rejected_commands' and int(v.value) >= 1
                                       for m in diag.msgs for s in m.status for v in s.values), 10,
                           'the future answer counted as rejected')
            assert proc.poll() is None
            states = [(_ns(m.header.stamp), tuple(m.position)) for m in js.msgs]
            for sub in list(probe.node.subscriptions):
                probe.node.destroy_subscription(sub)
            probe.node.destroy_publisher(pub)
            return sorted(set(states)), _pose(wrist.last).position.tolist()

    a = run(4)
    b = run(4)
    assert a == b
