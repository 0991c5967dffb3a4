"""Teleoperation benchmark: command-to-state latency of sim_node over DDS, and its real-time factor.

Starts `python -m softhand_sim.ros.sim_node` as a separate process (basket scene, camera off) and a probe
in this process. Latency = wall time from publishing a command to the first message that reflects it:
a synergy command -> the first joint_states whose synergy joint moved toward the new value by
SYNERGY_MOVED; a wrist twist or a wrist pose command -> the first wrist_pose whose palm moved by
PALM_MOVED along the commanded direction (the palm's own jitter is below 10 um at rest). Measured at
real_time_factor 1.0 (what a person feels). Then, side by side in one run, the free-running rate
(real_time_factor 0) quiet and under a 1 kHz synergy_command flood from a separate process. CPU
figures beside the wall figures: the sim_node process's CPU seconds (from /proc) per simulated second
in each phase, and the load average, since the machine is shared.
Target: latency_ms_p95 <= 20.

    python -m softhand_sim.benchmarks.teleop_bench [--json] [--trials N]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import statistics
import subprocess
import sys
import time

from softhand_sim.ros.domain import cpu_seconds, stop_process

TARGET_P95_MS = 20.0
SYNERGY_MOVED = 1e-3   # rad of the synergy joint
PALM_MOVED = 2e-5      # m along the commanded direction (an earlier version scaled this by the command,
                       # so a pose command counted only after 0.67 mm of motion, ~2 steps late)
_PKG_ROOT = pathlib.Path(__file__).resolve().parents[2]   # src/softhand_sim

# A flood of argv[1] Hz for argv[2] s of synergy commands (or on the topic argv[3], which nobody need
# take: the control, no subscriber waited for), from its own process; prints 'sent seconds'.
FLOOD_SCRIPT = r'''
import sys, time
import rclpy
from std_msgs.msg import Float64
rate, duration = float(sys.argv[1]), float(sys.argv[2])
topic = sys.argv[3] if len(sys.argv) > 3 else '/synergy_command'
rclpy.init()
node = rclpy.create_node('flood')
pub = node.create_publisher(Float64, topic, 10)
end = time.monotonic() + (10 if topic == '/synergy_command' else 0)
while pub.get_subscription_count() == 0 and time.monotonic() < end:
    time.sleep(0.05)
t0, k = time.monotonic(), 0
while time.monotonic() - t0 < duration:
    pub.publish(Float64(data=0.3))   # FLOOD_SYNERGY, held before: the physics does the same work
    k += 1
    delay = t0 + k / rate - time.monotonic()
    if delay > 0:
        time.sleep(delay)
print(k, time.monotonic() - t0)
'''


def _log(*a):
    print(*a, file=sys.stderr, flush=True)


def _env():
    env = os.environ.copy()
    env['PYTHONPATH'] = os.pathsep.join([str(_PKG_ROOT), env.get('PYTHONPATH', '')])
    return env


def _start_sim(rtf: float):
    cmd = [sys.executable, '-m', 'softhand_sim.ros.sim_node', '--ros-args', '-p', f'real_time_factor:={rtf}',
           '-p', 'camera_rate:=0.0', '-p', 'scene:=basket']
    return subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL)


def _percentile(values, q):
    v = sorted(values)
    if not v:
        return float('nan')
    k = (len(v) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(v) - 1)
    return v[lo] + (v[hi] - v[lo]) * (k - lo)


class _Probe:
    def __init__(self):
        import rclpy
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node('teleop_bench')
        self.executor = rclpy.executors.SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.js = None       # (receive time, synergy position)
        self.wrist = None    # (receive time, position)
        self.clock_ns = None
        self.watch = None    # callable(kind, t, value) while a trial waits
        self.node.create_subscription(JointState, '/joint_states', self._on_js, 10)
        self.node.create_subscription(PoseStamped, '/wrist_pose', self._on_wrist, 10)
        self.node.create_subscription(Clock, '/clock', self._on_clock,
                                      QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.synergy_pub = self.node.create_publisher(Float64, '/synergy_command', 10)
        self.twist_pub = self.node.create_publisher(TwistStamped, '/wrist_twist_command', 10)
        self.pose_pub = self.node.create_publisher(PoseStamped, '/wrist_pose_command', 10)
        self.Float64, self.TwistStamped, self.PoseStamped = Float64, TwistStamped, PoseStamped

    def _on_js(self, msg):
        t = time.monotonic()
        try:
            v = msg.position[list(msg.name).index('soft_hand_synergy_joint')]
        except ValueError:
            v = msg.position[0]
        self.js = (t, v)
        if self.watch:
            self.watch('js', t, v)

    def _on_wrist(self, msg):
        t = time.monotonic()
        p = msg.pose.position
        self.wrist = (t, (p.x, p.y, p.z))
        if self.watch:
            self.watch('wrist', t, self.wrist[1])

    def _on_clock(self, msg):
        self.clock_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def wait(self, pred, timeout, what):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return
            self.executor.spin_once(timeout_sec=0.01)
        raise TimeoutError(f'timed out waiting for {what}')

    def trial(self, publish, kind, moved, timeout=1.0):
        """Publish a command; the latency (s) to the first message of kind for which moved(value)."""
        hit = []

        def watch(k, t, value):
            if k == kind and not hit and moved(value):
                hit.append(t)

        self.watch = watch
        t0 = time.monotonic()
        publish()
        end = t0 + timeout
        while not hit and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)
        self.watch = None
        return hit[0] - t0 if hit else None

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def _latency(probe, trials, orientation):
    out = {'synergy': [], 'twist': [], 'pose': []}
    missed = 0
    for k in range(trials):
        # synergy: alternate 0.6 / 0.1 from a settled hand
        target = 0.6 if k % 2 == 0 else 0.1
        s0 = probe.js[1]
        sign = 1.0 if target > s0 else -1.0
        lat = probe.trial(lambda t=target: probe.synergy_pub.publish(probe.Float64(data=t)), 'js',
                          lambda v, s0=s0, sign=sign: sign * (v - s0) > SYNERGY_MOVED)
        probe.spin_for(0.4)
        # twist: +-x at 0.1 m/s, then stop
        v = 0.1 if k % 2 == 0 else -0.1
        x0 = probe.wrist[1][0]
        tw = probe.TwistStamped()
        tw.header.frame_id = 'world'
        tw.twist.linear.x = v
        lat_t = probe.trial(lambda tw=tw: probe.twist_pub.publish(tw), 'wrist',
                            lambda p, x0=x0, v=v: (p[0] - x0) * math.copysign(1.0, v) > PALM_MOVED)
        probe.spin_for(0.15)
        probe.twist_pub.publish(probe.TwistStamped())   # stop ('' frame = world)
        probe.spin_for(0.3)
        # pose: 3 cm along y and back
        p0 = probe.wrist[1]
        dy = 0.03 if k % 2 == 0 else -0.03
        ps = probe.PoseStamped()
        ps.header.frame_id = 'world'
        ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = p0[0], p0[1] + dy, p0[2]
        o = ps.pose.orientation
        o.x, o.y, o.z, o.w = orientation   # the palm's own orientation: a pure translation
        lat_p = probe.trial(lambda ps=ps: probe.pose_pub.publish(ps), 'wrist',
                            lambda p, p0=p0, dy=dy: (p[1] - p0[1]) * math.copysign(1.0, dy) > PALM_MOVED)
        probe.spin_for(0.4)
        for name, value in (('synergy', lat), ('twist', lat_t), ('pose', lat_p)):
            if value is None:
                missed += 1
            else:
                out[name].append(1e3 * value)
    return out, missed



def _rate(probe, seconds, sim=None):
    """(sim seconds per wall second, sim_node CPU seconds per sim second) over a window."""
    probe.spin_for(0.2)
    s0, w0 = probe.clock_ns, time.monotonic()
    c0 = cpu_seconds(sim.pid) if sim is not None else float('nan')
    probe.spin_for(seconds)
    sim_s = (probe.clock_ns - s0) * 1e-9
    cpu = (cpu_seconds(sim.pid) - c0) / sim_s if sim is not None and sim_s > 0 else float('nan')
    return sim_s / (time.monotonic() - w0), cpu


FLOOD_SYNERGY = 0.3               # the flood's command (FLOOD_SCRIPT)
SETTLE_S = 3.0                     # wall s for the hand to reach it before the windows
CONTROL_TOPIC = '/flood_control'   # a topic nobody subscribes: what the flood costs the machine alone


# One flooding process for every window, switched by a line on stdin ('flood': /synergy_command,
# 'control': argv[2], 'quiet': none, 'exit'), so no window pays for a process start or a discovery.
# Leaving a flood, it prints the phase, the messages it sent and the seconds it took.
SWITCHED_FLOOD_SCRIPT = r'''
import sys, threading, time
import rclpy
from std_msgs.msg import Float64
rate, control = float(sys.argv[1]), sys.argv[2]
rclpy.init()
node = rclpy.create_node('flood')
pubs = {'flood': node.create_publisher(Float64, '/synergy_command', 10),
        'control': node.create_publisher(Float64, control, 10)}
end = time.monotonic() + 20
while pubs['flood'].get_subscription_count() == 0 and time.monotonic() < end:
    time.sleep(0.05)
phase = ['quiet']
def read():
    for line in sys.stdin:
        phase[0] = line.strip()
    phase[0] = 'exit'
threading.Thread(target=read, daemon=True).start()
print('ready', flush=True)
msg = Float64(data=0.3)   # FLOOD_SYNERGY, held before: the physics does the same work
while phase[0] != 'exit':
    now, t0, k = phase[0], time.monotonic(), 0
    pub = pubs.get(now)
    while phase[0] == now:
        if pub is None:
            time.sleep(0.005)
            continue
        pub.publish(msg)
        k += 1
        delay = t0 + k / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    if pub is not None:
        print(now, k, time.monotonic() - t0, flush=True)
'''


def _rates_side_by_side(probe, pairs, window, sim, hz=1000):
    """`pairs` times: a quiet window, then a window under a flood of synergy commands and one under
    the same flood on CONTROL_TOPIC, the two in alternating order (ABBA), from one process that
    floods throughout: ([quiet], [flooded], [control]) of _rate's pairs and the flood's achieved Hz.
    Short windows side by side, many times, so a host whose speed drifts from second to second
    weighs on both halves of a pair alike. The hand is first given the flood's own command and let
    settle, so every window steps the same hand pose (closing the fingers in the first flooded
    window once cost it a third of its rate)."""
    from std_msgs.msg import Float64

    probe.wait(lambda: probe.synergy_pub.get_subscription_count(), 20, 'synergy_command subscription')
    probe.synergy_pub.publish(Float64(data=FLOOD_SYNERGY))
    probe.spin_for(SETTLE_S)
    sender = subprocess.Popen([sys.executable, '-c', SWITCHED_FLOOD_SCRIPT, str(hz), CONTROL_TOPIC],
                              env=_env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    out = {'quiet': [], 'flood': [], 'control': []}
    achieved = {'flood': [], 'control': []}
    try:
        ready = sender.stdout.readline().strip()   # blocks until discovery: bounded by the script's 20 s
        if ready != 'ready':
            raise RuntimeError(f'the flooding process did not start ({ready!r})')
        for k in range(pairs):
            out['quiet'].append(_rate(probe, window, sim))
            for phase in (('flood', 'control') if k % 2 == 0 else ('control', 'flood')):
                sender.stdin.write(phase + '\n')
                sender.stdin.flush()
                out[phase].append(_rate(probe, window, sim))
                sender.stdin.write('quiet\n')
                sender.stdin.flush()
                left, sent, took = sender.stdout.readline().split()
                if left != phase:
                    raise RuntimeError(f'the flooding process reported {left!r} for the {phase!r} window')
                achieved[phase].append(float(sent) / float(took))
        sender.stdin.close()
        sender.wait(timeout=20)
    finally:
        stop_process(sender)
    return out['quiet'], out['flood'], out['control'], achieved


def _pair_ratios(flooded, control):
    """Per pair, (flooded rate / control rate, control CPU per sim s / flooded CPU per sim s)."""
    return ([f[0] / c[0] for f, c in zip(flooded, control)],
            [c[1] / f[1] for f, c in zip(flooded, control)])


def flood_cost(pairs: int = 16, window: float = 1.5, hz: int = 2000) -> dict:
    """sim_node free-running (real_time_factor 0) quiet, under a `hz` synergy-command flood, and under
    the same flood on a topic nobody takes (the control: the sender's and DDS's own cost), in `pairs`
    interleaved pairs of windows: flood_vs_control = the median over pairs of flooded rate / control
    rate (target at least 0.9). Beside it, cpu_control_vs_flood = the same median of sim_node's CPU
    seconds per sim second under the control over those under the flood: the node's own cost of the
    flood, which depends less on how a loaded machine shares its cores (the rate does: a matched
    reader also costs the sender CPU)."""
    from softhand_sim.ros.domain import reserve_ros_domain

    if 'ROS_DOMAIN_ID' not in os.environ:
        reserve_ros_domain()
    probe = _Probe()
    try:
        sim = _start_sim(0.0)
        try:
            probe.wait(lambda: probe.clock_ns, 60, 'sim_node (rtf 0)')
            probe.spin_for(2.0)
            load0 = os.getloadavg()[0]
            quiet, flooded, control, achieved = _rates_side_by_side(probe, pairs, window, sim, hz)
        finally:
            stop_process(sim)
    finally:
        probe.close()
    rate_ratios, cpu_ratios = _pair_ratios(flooded, control)
    med = {k: statistics.median(r for r, _ in v) for k, v in
           (('quiet', quiet), ('flooded', flooded), ('control', control))}
    cpu = {k: statistics.median(c for _, c in v) for k, v in (('flooded', flooded), ('control', control))}
    return {'flood_hz': hz, 'pairs': pairs, 'window_s': window,
            'achieved_hz_flooded': round(statistics.median(achieved['flood'])),
            'achieved_hz_control': round(statistics.median(achieved['control'])),
            'rtf_quiet': round(med['quiet'], 4), 'rtf_flooded': round(med['flooded'], 4),
            'rtf_control': round(med['control'], 4),
            'flood_vs_control': round(statistics.median(rate_ratios), 4),
            'flood_vs_control_pairs': [round(r, 3) for r in rate_ratios],
            'cpu_per_sim_s_flooded': round(cpu['flooded'], 4),
            'cpu_per_sim_s_control': round(cpu['control'], 4),
            'cpu_control_vs_flood': round(statistics.median(cpu_ratios), 4),
            'flood_load_average': [round(load0, 2), round(os.getloadavg()[0], 2)]}


def run(trials: int = 30, window: float = 3.0, rounds: int = 2) -> dict:
    from softhand_sim.ros.domain import reserve_ros_domain

    reserve_ros_domain()
    probe = _Probe()
    result = {'trials': trials, 'target_p95_ms': TARGET_P95_MS, 'cpu_count': os.cpu_count()}
    try:
        sim = _start_sim(1.0)
        try:
            probe.wait(lambda: probe.js is not None and probe.wrist is not None and probe.clock_ns, 60,
                       'sim_node (rtf 1.0)')
            probe.wait(lambda: probe.synergy_pub.get_subscription_count() and
                       probe.twist_pub.get_subscription_count() and probe.pose_pub.get_subscription_count(),
                       20, 'command subscriptions')
            probe.spin_for(1.0)
            orientation = _wrist_orientation(probe)
            _log(f'latency: {trials} trials of synergy, twist and pose commands at real_time_factor 1.0')
            result['load_average_latency'] = round(os.getloadavg()[0], 2)
            c0, s0 = cpu_seconds(sim.pid), probe.clock_ns
            lat, missed = _latency(probe, trials, orientation)
            sim_s = (probe.clock_ns - s0) * 1e-9
            result['paced_cpu_per_sim_s'] = round((cpu_seconds(sim.pid) - c0) / sim_s, 4)
            rtf, _ = _rate(probe, window, sim)
            result['paced_rtf'] = round(rtf, 4)
        finally:
            stop_process(sim)
        all_ms = lat['synergy'] + lat['twist'] + lat['pose']
        result['latency_ms_p50'] = round(_percentile(all_ms, 0.5), 2)
        result['latency_ms_p95'] = round(_percentile(all_ms, 0.95), 2)
        result['latency_ms_max'] = round(max(all_ms), 2) if all_ms else None
        result['latency_by_command'] = {
            k: {'p50': round(_percentile(v, 0.5), 2), 'p95': round(_percentile(v, 0.95), 2), 'n': len(v)}
            for k, v in lat.items()}
        result['missed'] = missed
        probe.js = probe.wrist = probe.clock_ns = None
        sim = _start_sim(0.0)
        try:
            probe.wait(lambda: probe.clock_ns, 60, 'sim_node (rtf 0)')
            probe.spin_for(2.0)
            _log(f'free-running rate, quiet and under a 1 kHz flood, {rounds} x {window} s each')
            result['load_average_before'] = round(os.getloadavg()[0], 2)
            quiet, flooded, control, _ = _rates_side_by_side(probe, rounds, window, sim)
            result['load_average_after'] = round(os.getloadavg()[0], 2)
        finally:
            stop_process(sim)
        result['rtf_achieved'] = round(max(r for r, _ in quiet), 4)
        result['rtf_achieved_windows'] = [round(r, 4) for r, _ in quiet]
        result['rtf_flood_windows'] = [round(r, 4) for r, _ in flooded]
        result['flood_rate_ratio'] = round(max(r for r, _ in flooded) / result['rtf_achieved'], 4)
        result['rtf_control_windows'] = [round(r, 4) for r, _ in control]
        result['flood_vs_control'] = round(statistics.median(_pair_ratios(flooded, control)[0]), 4)
        # CPU seconds per simulated second: 1 / this is the rate one free core would give
        result['cpu_per_sim_s_windows'] = [round(c, 4) for _, c in quiet]
        result['cpu_per_sim_s_flood_windows'] = [round(c, 4) for _, c in flooded]
        result['rtf_cpu'] = round(1.0 / min(c for _, c in quiet), 4)
        result['p95_ok'] = bool(result['latency_ms_p95'] <= TARGET_P95_MS)
    finally:
        probe.close()
    return result


def _wrist_orientation(probe):
    got = []
    sub = probe.node.create_subscription(probe.PoseStamped, '/wrist_pose',
                                         lambda m: got.append(m.pose.orientation), 10)
    probe.wait(lambda: got, 10, 'a wrist pose')
    probe.node.destroy_subscription(sub)
    o = got[-1]
    return (o.x, o.y, o.z, o.w)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    ap.add_argument('--trials', type=int, default=30, help='trials per command kind')
    ap.add_argument('--window', type=float, default=3.0, help='seconds per rate window')
    args = ap.parse_args(argv)
    if args.trials < 1 or args.window <= 0:
        ap.error('--trials must be >= 1 and --window > 0')
    result = run(args.trials, args.window)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{'metric':<28}{'value':>12}")
        for k in ('latency_ms_p50', 'latency_ms_p95', 'latency_ms_max', 'missed', 'paced_rtf',
                  'paced_cpu_per_sim_s', 'load_average_latency', 'rtf_achieved', 'rtf_cpu',
                  'flood_rate_ratio', 'load_average_before', 'p95_ok'):
            print(f'{k:<28}{result.get(k)!s:>12}')
        for k, v in result['latency_by_command'].items():
            print(f"{'  ' + k + ' p50/p95 (n)':<28}{v['p50']:>6} / {v['p95']} ({v['n']})")
        print(f"{'free rate quiet / flood':<28}{result['rtf_achieved_windows']} / "
              f"{result['rtf_flood_windows']}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
