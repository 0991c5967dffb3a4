"""./softhand picture refuses what is not a bag, or a bag without the hand, in one line."""

from softhand_sim.recording import bag_picture
from softhand_sim.recording.bag import BagWriter


def test_not_a_bag_a_missing_file_and_bad_frames_are_one_line(tmp_path, capsys):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not a bag at all')
    for argv in ([str(junk)], [str(tmp_path / 'missing.mcap')], [str(junk), '--frames', '0']):
        assert bag_picture.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith('softhand picture: ') and '\n' not in err and 'Traceback' not in err, err
    assert not (tmp_path / 'junk.png').exists()


def test_a_bag_without_joint_states_has_nothing_to_picture(tmp_path, capsys):
    w = BagWriter(tmp_path / 'empty.mcap')
    w.add_topic('/state', 'std_msgs/msg/String', {'reliability': 'reliable', 'durability': 'volatile',
                                                  'depth': 10})
    string = w.types.types['std_msgs/msg/String']
    w.write('/state', 1, w.serialize(string(data='wait'), 'std_msgs/msg/String'))
    w.close()
    assert bag_picture.main([str(tmp_path / 'empty.mcap')]) == 2
    assert 'no /joint_states' in capsys.readouterr().err
