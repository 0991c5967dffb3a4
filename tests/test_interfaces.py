"""interfaces_doc/ is the truth: every node's live endpoints and parameters match its YAML file."""

import pathlib

import pytest

from harness import RCLPY_ENDPOINTS, Probe, live_interface, running
from softhand_sim.ros.interface_spec import LiveNode, compare, load_spec, render_markdown
from softhand_task.launch.launcher import find_executable

ROOT = pathlib.Path(__file__).resolve().parent.parent
SPECS = load_spec(ROOT / 'interfaces_doc')
# executables that are command-line tools, not nodes
NOT_NODES = {('softhand_planner', 'grasp_db')}


@pytest.fixture
def probe():
    p = Probe('interface_probe')
    yield p
    p.close()


def test_readme_is_generated_from_the_yaml_files():
    assert (ROOT / 'interfaces_doc' / 'README.md').read_text() == render_markdown(SPECS), \
        'interfaces_doc/README.md is stale: run python tools/gen_interfaces_doc.py'


def test_every_installed_node_has_a_spec():
    import configparser
    missing, seen = [], 0
    for cfg_path in sorted((ROOT / 'src').glob('*/setup.cfg')):   # console scripts in setup.cfg
        pkg = cfg_path.parent.name
        cfg = configparser.ConfigParser()
        cfg.read(cfg_path)
        scripts = cfg.get('options.entry_points', 'console_scripts', fallback='')
        for exe in [line.split('=')[0].strip() for line in scripts.splitlines() if '=' in line]:
            seen += 1
            if (pkg, exe) in NOT_NODES:
                continue
            find_executable(pkg, exe)  # installed where ros2 run looks
            if not any(s['package'] == pkg and s['executable'] == exe for s in SPECS.values()):
                missing.append(f'{pkg}/{exe}')
    assert seen >= 6, f'only {seen} console scripts found in the packages\' setup.cfg'
    assert not missing, f'executables without an interfaces_doc spec: {missing}'


def test_compare_reports_both_directions():
    spec = {'node': 'n', 'publishers': [{'name': '/a', 'type': 'std_msgs/msg/String',
                                         'qos': {'reliability': 'reliable', 'durability': 'volatile'}}],
            'subscriptions': [], 'services': [],
            'parameters': [{'name': 'k', 'type': 'integer', 'default': 1, 'range': [0, 5, 1]}]}
    live = LiveNode(publishers={'/b': 'std_msgs/msg/String', '/rosout': 'rcl_interfaces/msg/Log'},
                    parameters={'k': {'type': 'integer', 'read_only': False, 'range': [0, 9, 1],
                                      'default': 1}, 'extra': {'type': 'bool'}})
    diffs = compare(spec, live)
    assert any('/a is in the spec but not in the graph' in d for d in diffs)
    assert any('/b (std_msgs/msg/String) is in the graph but not in the spec' in d for d in diffs)
    assert any('parameter k has range' in d for d in diffs)
    assert any('parameter extra is declared but not in the spec' in d for d in diffs)
    assert not any('/rosout' in d for d in diffs)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('node_name', sorted(SPECS))
def test_live_node_matches_its_spec(node_name, probe):
    spec = SPECS[node_name]
    own = [e['name'] for kind in ('publishers', 'subscriptions', 'services') for e in spec[kind]
           if e['name'] not in RCLPY_ENDPOINTS]
    with running(spec['package'], spec['executable']) as node:
        live = live_interface(probe, node_name, own_endpoints=bool(own))
        assert node.alive(), node.output()[-3000:]
    assert compare(spec, live) == []


@pytest.mark.ros
@pytest.mark.slow
def test_a_renamed_topic_fails_the_check(probe):
    """Remapping one published topic of a real node makes the comparison fail in both directions."""
    name = 'sim_node' if 'sim_node' in SPECS else next(n for n in sorted(SPECS) if SPECS[n]['publishers'])
    spec = SPECS[name]
    topic = spec['publishers'][0]['name']
    with running(spec['package'], spec['executable'], remaps={topic: topic + '_renamed'}):
        live = live_interface(probe, name)
    diffs = compare(spec, live)
    assert f'{name}: publisher {topic} is in the spec but not in the graph' in diffs
    assert any(d.startswith(f'{name}: publisher {topic}_renamed') for d in diffs)
