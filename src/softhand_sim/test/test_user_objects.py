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
