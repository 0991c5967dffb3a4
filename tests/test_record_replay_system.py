"""A short run of sim_node recorded by the recorder node, then replayed by the player node: the bag
holds every topic sim_node publishes and TF for every control step, and a subscriber of the replay
receives byte for byte what was recorded."""

import pathlib

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from harness import Probe, running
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
    """sim_node running in real time, recorded for `steps` control steps after the recorder took its
    topics (counted by the probe: a loaded machine runs the simulator slower than real time)."""
    def subscribed():
        subs = probe.node.get_subscriptions_info_by_topic('/wrist_pose')
        return any(i.node_name == 'recorder' for i in subs)
    seen = []
    sub = probe.node.create_subscription(JointState, '/joint_states', seen.append, RELIABLE)
    with running('softhand_sim', 'sim_node', params={'camera_rate': 0.0, 'gui': False}):
        with running('softhand_sim', 'recorder', params={'out': str(bag)}) as rec:
            probe.wait_for(subscribed, 60, 'the recorder to subscribe')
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
