"""The bag writer and reader, and the TF tree a recording carries (no ROS)."""

import numpy as np
import pytest

from softhand_sim.hand.model import load_hand_model
from softhand_sim.poses import quat_to_matrix
from softhand_sim.recording.bag import Bag, BagWriter, typestore
from softhand_sim.recording.tf_tree import TF_TYPE, HandTfTree, PoseTf

TYPES = typestore()


def _matrix(tr):
    r, p = tr.transform.rotation, tr.transform.translation
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix([r.x, r.y, r.z, r.w])
    m[:3, 3] = [p.x, p.y, p.z]
    return m


@pytest.mark.parametrize('hand', ['softhand', 'threefinger'])
def test_the_tf_tree_composes_to_the_models_forward_kinematics(hand):
    model = load_hand_model(hand)
    tree = HandTfTree.from_description(model.urdf_path.read_text(), TYPES)
    q = model.free_closure(0.6)
    names = list(q)
    msg = tree.joint_message(0, names, [q[n] for n in names])
    transforms = list(msg.transforms) + list(tree.static_message().transforms)
    frames = {tree.base_frame: np.eye(4)}
    while len(frames) < len(transforms) + 1:
        grown = len(frames)
        for tr in transforms:
            if tr.header.frame_id in frames and tr.child_frame_id not in frames:
                frames[tr.child_frame_id] = frames[tr.header.frame_id] @ _matrix(tr)
        assert len(frames) > grown, 'the TF tree is not connected'
    fk = model.forward_kinematics(q)
    assert set(frames) == set(fk)
    for link, m in fk.items():
        np.testing.assert_allclose(frames[link], m, atol=1e-12)


def test_the_fixed_layout_gives_rosbags_bytes():
    model = load_hand_model('softhand')
    tree = HandTfTree.from_description(model.urdf_path.read_text(), TYPES)
    rng = np.random.default_rng(3)
    names = tree.joints[::-1]           # any order; joints not named stand at 0
    for stamp in (0, 1_234_567_890_123, 5):
        pos = rng.uniform(-1, 1, len(names))
        want = bytes(TYPES.serialize_cdr(tree.joint_message(stamp, names, pos), TF_TYPE))
        assert tree.joint_cdr(stamp, names, pos) == want
    poses = PoseTf(TYPES)
    args = (7, 'world', ['mug', 'soap_bar'], [(1, 2, 3), (4, 5, 6)], [(0, 0, 0, 1), (0, 0.6, 0, 0.8)])
    assert poses.cdr(*args) == bytes(TYPES.serialize_cdr(poses.message(*args), TF_TYPE))


def test_a_bag_is_one_mcap_file_that_reads_back(tmp_path):
    JointState = TYPES.types['sensor_msgs/msg/JointState']
    Header, Time = TYPES.types['std_msgs/msg/Header'], TYPES.types['builtin_interfaces/msg/Time']
    msgs = [bytes(TYPES.serialize_cdr(JointState(header=Header(stamp=Time(sec=k, nanosec=0), frame_id=''),
                                                 name=['a'], position=np.array([0.1 * k]),
                                                 velocity=np.array([], float), effort=np.array([], float)),
                                      'sensor_msgs/msg/JointState')) for k in range(5)]
    path = tmp_path / 'run.mcap'
    bag = BagWriter(path)
    bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState', {'reliability': 'reliable',
                                                                   'durability': 'volatile', 'depth': 10})
    bag.add_topic('/robot_description', 'std_msgs/msg/String',
                  {'reliability': 'reliable', 'durability': 'transient_local', 'depth': 1})
    for k, m in enumerate(msgs):
        bag.write('/joint_states', 1000 + k, m)
    bag.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['run.mcap']
    with Bag(path) as b:
        assert b.topics['/joint_states'][0] == 'sensor_msgs/msg/JointState'
        assert b.topics['/robot_description'][1]['durability'] == 'transient_local'
        got = list(b.messages())
    assert [(t, ts, d) for t, _, ts, d in got] == [('/joint_states', 1000 + k, m) for k, m in enumerate(msgs)]
    with pytest.raises(FileExistsError):
        BagWriter(path)
    with pytest.raises(ValueError):
        BagWriter(tmp_path / 'run.bag')


def test_only_generated_meshes_are_served():
    from softhand_sim.world.mesh_assets import MESH_URI, mesh_asset, mesh_uri
    from softhand_sim.world.objects import get_object

    path = get_object('soap_bar').visual_file()
    assert mesh_uri(path) == MESH_URI + path.name
    assert mesh_asset(mesh_uri(path)) == path.read_bytes()
    for uri in ('file:///etc/passwd', MESH_URI + '../x.obj', MESH_URI + 'a/b.obj', MESH_URI, MESH_URI + '.x',
                MESH_URI + 'missing.obj'):
        assert mesh_asset(uri) is None, uri
