"""A short run of sim_node recorded by the recorder node, then replayed by the player node: the bag
holds every topic sim_node publishes and TF for every control step, and a subscriber of the replay
receives byte for byte what was recorded."""

import pathlib

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String

from harness import Probe, running
from softhand_sim.hand.model import load_hand_model
from softhand_sim.recording.bag import Bag
from softhand_sim.ros.interface_spec import load_spec

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = pathlib.Path(__file__).resolve().parent.parent
SIM_SPEC = load_spec(ROOT / 'interfaces_doc')['sim_node']
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
REPLAYED = {'/joint_states': (JointState, RELIABLE), '/wrist_pose': (PoseStamped, RELIABLE),
            '/robot_description': (String, LATCHED)}
PALM = 'palm_link'


@pytest.fixture
def probe():
    p = Probe('record_probe')
    yield p
    p.close()


def _record(probe, bag, steps=100):
    """sim_node running in real time, recorded for `steps` control steps after the hand began to close
    (counted by the probe: a loaded machine runs the simulator slower than real time)."""
    def subscribed():
        subs = probe.node.get_subscriptions_info_by_topic('/wrist_pose')
        return any(i.node_name == 'recorder' for i in subs)
    seen = []
    sub = probe.node.create_subscription(JointState, '/joint_states', seen.append, RELIABLE)
    synergy = probe.node.create_publisher(Float64, '/synergy_command', 10)
    sigma_joint = load_hand_model('softhand').synergy_joint

    def closing():
        return bool(seen) and dict(zip(seen[-1].name, seen[-1].position)).get(sigma_joint, 0.0) > 0.05
    with running('softhand_sim', 'sim_node', params={'camera_rate': 0.0, 'gui': False}):
        with running('softhand_sim', 'recorder', params={'out': str(bag)}) as rec:
            probe.wait_for(subscribed, 60, 'the recorder to subscribe')
            probe.wait_for(lambda: synergy.get_subscription_count() > 0, 60, 'sim_node to take synergy')
            probe.publish_until(synergy, Float64(data=1.0), closing, 60, 'the hand to close')   # recorded
            start = len(seen)
            probe.wait_for(lambda: len(seen) >= start + steps, 120, f'{steps} joint states')
            assert rec.alive(), rec.output()[-3000:]
        assert rec.proc.returncode == 0, rec.output()[-3000:]
    probe.node.destroy_subscription(sub)


def _replay(probe, bag) -> dict:
    """The raw messages of REPLAYED a subscriber receives while the player plays the bag."""
    got = {t: [] for t in REPLAYED}
    for topic, (cls, qos) in REPLAYED.items():
        probe.node.create_subscription(cls, topic, lambda data, t=topic: got[t].append(data), qos, raw=True)
    params = {'bag': str(bag), 'rate': 4.0, 'wait_for_subscribers': 1, 'topics': ','.join(REPLAYED)}
    with running('softhand_sim', 'player', params=params) as player:
        probe.wait_for(lambda: not player.alive(), 120, 'the player to finish')
        probe.spin_for(0.5)
        assert player.proc.returncode == 0, player.output()[-3000:]
    return got


@pytest.mark.timeout(240)
def test_a_recorded_run_holds_every_topic_with_tf_and_replays_byte_for_byte(probe, tmp_path):
    bag = tmp_path / 'run.mcap'
    _record(probe, bag)
    with Bag(bag) as b:
        topics = b.topics
        recorded = {t: [d for _, _, _, d in b.messages([t])] for t in REPLAYED}
        tf = [b.decode(d, typ).transforms for _, typ, _, d in b.messages(['/tf'])]
        static = [b.decode(d, typ).transforms for _, typ, _, d in b.messages(['/tf_static'])]
        object_poses = sum(1 for _ in b.messages(['/object_poses']))
        scene = [b.decode(d, typ) for _, typ, _, d in b.messages(['/scene'])][-1]
        object_ids = [m.text for m in scene.markers if m.ns == 'objects']
    missing = {e['name'] for e in SIM_SPEC['publishers']} - set(topics)
    assert not missing, f'sim_node topics not in the bag: {missing}'
    assert topics['/robot_description'][1]['durability'] == 'transient_local'
    assert len(recorded['/robot_description']) == 1 and len(static) == 1
    joints = [deserialize_message(d, JointState) for d in recorded['/joint_states']]
    assert len(joints) >= 100
    hand = [m for m in tf if m[0].header.frame_id != 'world']
    assert len(hand) == len(joints), 'a /tf message of the hand for every joint state'
    assert [(m[0].header.stamp.sec, m[0].header.stamp.nanosec) for m in hand] == \
        [(j.header.stamp.sec, j.header.stamp.nanosec) for j in joints]
    assert len(hand[0]) == len(joints[0].name)        # every movable joint names one link
    wrist = [m for m in tf if m[0].child_frame_id == PALM]
    assert len(wrist) == len(recorded['/wrist_pose'])
    objects = [m for m in tf if m[0].header.frame_id == 'world' and m[0].child_frame_id != PALM]
    assert len(objects) == object_poses and objects, 'a /tf message of the objects for every object_poses'
    assert {t.child_frame_id for t in objects[-1]} == set(object_ids)

    got = _replay(probe, bag)
    for topic in REPLAYED:
        assert got[topic] == recorded[topic], \
            f'{topic}: {len(got[topic])} received, {len(recorded[topic])} recorded'
    replayed = [deserialize_message(d, JointState) for d in got['/joint_states']]
    assert [(list(m.name), list(m.position), list(m.velocity), list(m.effort)) for m in replayed] == \
        [(list(m.name), list(m.position), list(m.velocity), list(m.effort)) for m in joints]
    _the_bag_alone_pictures_the_run(bag, tmp_path, object_ids)


def _the_bag_alone_pictures_the_run(bag, tmp_path, object_ids):
    import numpy as np
    from PIL import Image

    from softhand_sim.recording import bag_picture

    run = bag_picture.read_run(bag)
    assert (run.scene, run.hand, run.object_ids) == ('basket', 'softhand', object_ids)
    first, last = run.joints[0][0], run.joints[-1][0]
    sigma = [q[run.synergy_joint] for _, q in run.joints]
    assert sigma[-1] > sigma[0] + 0.1, 'the closing was recorded'
    frames = [np.asarray(f, dtype=int) for f in bag_picture.render_frames(run, [first, last])]
    assert np.abs(frames[0] - frames[1]).sum(axis=2).astype(bool).mean() > 0.002, 'the closed hand shows'
    png = bag_picture.picture(bag, tmp_path / 'run.png', frames=3)
    assert Image.open(png).size == (3 * bag_picture.FRAME_W, bag_picture.FRAME_H + bag_picture.PLOT_H)
