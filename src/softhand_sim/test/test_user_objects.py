"""Objects a user brings by path: a file is recognised as one, a mesh in millimetres is refused with a
message that says so, and a scene holds a file's object under the path as given (what the other nodes
load)."""

import pytest
import trimesh

from softhand_sim.world.objects import ObjectError
from softhand_sim.world.scenes import SceneError, build_scene
from softhand_sim.world.user_objects import (
    MAX_EXTENT,
    UnitsError,
    is_file_object,
    is_object_path,
    scene_object,
    user_object,
)


def _box(path, size):
    trimesh.creation.box(extents=size).export(str(path))
    return str(path)


def test_paths_and_library_ids_are_told_apart():
    assert is_object_path('/data/tea_box.obj') and is_object_path('tea_box.STL')
    assert is_object_path('objects/thing.urdf') and not is_object_path('soap_bar')
    assert not is_file_object(user_object('soap_bar'))


def test_a_mesh_in_millimetres_is_refused_and_one_in_metres_taken(tmp_path):
    ok = user_object(_box(tmp_path / 'tea_box.obj', (0.06, 0.09, 0.2)))
    assert is_file_object(ok) and max(ok.extents) == pytest.approx(0.2)
    with pytest.raises(UnitsError, match='millimetres') as err:
        user_object(_box(tmp_path / 'tea_box_mm.obj', (60.0, 90.0, 200.0)))
    assert '200 m across' in str(err.value) and f'{MAX_EXTENT:g} m' in str(err.value)
    assert isinstance(err.value, ObjectError)


def test_a_scene_holds_a_file_under_its_path(tmp_path):
    path = _box(tmp_path / 'tea_box.obj', (0.06, 0.09, 0.2))
    assert scene_object(path).id == path and scene_object('soap_bar').id == 'soap_bar'
    scene = build_scene('shelf', objects=['soap_bar', path], seed=1)
    assert scene.object_ids() == ['soap_bar', path]
    with pytest.raises(SceneError, match='millimetres'):
        build_scene('shelf', objects=[_box(tmp_path / 'big.obj', (60.0, 90.0, 200.0))], seed=1)


URDF = '''<?xml version="1.0"?>
<robot name="two_boxes">
  <link name="base">
    <inertial><mass value="0.2"/>
      <inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><mesh filename="package://my_objects/meshes/{mesh}"/></geometry></collision>
  </link>
  <link name="top">
    <inertial><mass value="0.1"/>
      <inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.05"/><geometry><box size="0.02 0.02 0.06"/></geometry></collision>
  </link>
  <joint name="fix" type="fixed"><parent link="base"/><child link="top"/><origin xyz="0.03 0 0.01"/></joint>
</robot>
'''


def _urdf(root, mesh='part.obj'):
    (root / 'my_objects' / 'meshes').mkdir(parents=True, exist_ok=True)
    (root / 'my_objects' / 'urdf').mkdir(exist_ok=True)
    _box(root / 'my_objects' / 'meshes' / 'part.obj', (0.08, 0.05, 0.02))
    path = root / 'my_objects' / 'urdf' / 'two_boxes.urdf'
    path.write_text(URDF.format(mesh=mesh))
    return str(path)


def test_a_urdf_is_every_link_with_package_paths_and_the_links_masses(tmp_path, monkeypatch):
    monkeypatch.setenv('SOFTHAND_CACHE', str(tmp_path / 'cache'))
    spec = user_object(_urdf(tmp_path))
    # the base's mesh (package:// resolved) and the top link's box, 0.02 + 0.08 m high together
    assert spec.extents == pytest.approx((0.08, 0.05, 0.10), abs=1e-6)
    assert spec.mass == pytest.approx(0.3) and spec.id == 'two_boxes' and spec.source.endswith('.urdf')
    assert scene_object(spec.source).id == spec.source
    with pytest.raises(ObjectError, match='cannot read URDF'):
        user_object(_urdf(tmp_path / 'broken', mesh='missing.obj'))
