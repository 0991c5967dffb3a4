"""Objects a user brings: a mesh (OBJ/STL/PLY/DAE) or a URDF given by its path, checked where it enters
the project (the scene, the planner, the database builder). No rclpy.

A file's object is identified by its content (ObjectSpec.mesh_hash), not its name: a grasp database
finds a moved or renamed copy under the id it was built with, and an edited file is a new object
(softhand_planner.database.grasp_db.GraspDB.stored_id). Its id in a scene is the path as given, so
every node that reads the scene can load the same file.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import pathlib

from softhand_sim.world.objects import (
    MESH_SUFFIXES,
    ObjectError,
    ObjectSpec,
    _atomic_write,
    cache_dir,
    get_object,
    load_object,
)

MAX_EXTENT = 2.0   # m: the hand spans 0.2 m and the shelf 0.5 m; a file read a thousand times too big
                   # (a mesh in millimetres) is far beyond this


class UnitsError(ObjectError):
    """An object file whose size says it is not in metres."""


def is_object_path(object_id: str) -> bool:
    """Whether an object id names a file (a path: a '/' or a mesh or URDF suffix) rather than a library
    object."""
    return '/' in object_id or pathlib.Path(object_id).suffix.lower() in (*MESH_SUFFIXES, '.urdf')


def is_file_object(spec: ObjectSpec) -> bool:
    """Whether the object was read from a file a user gave (not the procedural or pybullet library)."""
    return spec.source not in ('procedural', 'pybullet_data')


def check_units(spec: ObjectSpec) -> ObjectSpec:
    """The spec, or UnitsError when its size says the file is not in metres."""
    size = float(max(spec.extents))
    if is_file_object(spec) and size > MAX_EXTENT:
        raise UnitsError(
            f'object {spec.source!r} is {size:.3g} m across, more than {MAX_EXTENT:g} m: its file is '
            f'probably in millimetres ({size:.3g} mm would be {size / 1000:.3g} m); scale it to metres '
            'and give the new file')
    return spec


def user_object(object_id: str) -> ObjectSpec:
    """The checked ObjectSpec of a library id or a file path (ObjectError: unknown, unreadable, not in
    metres). A file is read again when it changed (its modification time or size): an edited file is
    a new object, also to a node that read the old one."""
    if not is_object_path(object_id):
        return check_units(get_object(object_id))
    try:
        st = pathlib.Path(object_id).stat()
    except OSError as exc:
        raise ObjectError(f'object file {object_id!r} cannot be read: {exc.strerror}') from None
    return check_units(_file_object(object_id, st.st_mtime_ns, st.st_size))


@functools.lru_cache(maxsize=64)
def _file_object(path: str, mtime_ns: int, size: int) -> ObjectSpec:
    return _urdf_object(path) if path.lower().endswith('.urdf') else load_object(path)


def _urdf_object(path: str) -> ObjectSpec:
    """A URDF (read with yourdfpy) as one rigid object: every link's collision geometry, meshes and
    primitives, placed where the links are at the zero configuration (movable joints held there),
    package:// resolved by yourdfpy beside and above the file; the links' masses summed (none given:
    density x volume). Its convex pieces and identity come from that geometry (load_object of the
    merged mesh, cached by content)."""
    import hashlib

    import trimesh
    import yourdfpy

    resolve = functools.partial(yourdfpy.filename_handler_magic, dir=os.path.dirname(path))
    try:
        urdf = yourdfpy.URDF.load(path, build_scene_graph=False, build_collision_scene_graph=True,
                                  load_meshes=False, load_collision_meshes=True, filename_handler=resolve)
        merged = urdf.collision_scene.to_mesh()
    except Exception as exc:  # noqa: BLE001 -- any parser or mesh failure is a broken file to the caller
        raise ObjectError(f'cannot read URDF {path!r}: {exc}') from None
    for link in urdf.robot.links:   # yourdfpy leaves out a mesh it cannot find: an error here
        for c in link.collisions:
            mesh = c.geometry.mesh
            if mesh is not None and not os.path.isfile(resolve(mesh.filename)):
                raise ObjectError(f'cannot read URDF {path!r}: link {link.name!r} names a mesh that is not '
                                  f'there: {mesh.filename}')
    if not isinstance(merged, trimesh.Trimesh) or len(merged.faces) == 0:
        raise ObjectError(f'URDF {path!r} has no collision geometry')
    mass = sum(float(link.inertial.mass) for link in urdf.robot.links
               if link.inertial is not None and link.inertial.mass) or None
    data = trimesh.exchange.obj.export_obj(merged, include_normals=False, include_texture=False)
    out = cache_dir() / f'urdf_{hashlib.sha256(data.encode()).hexdigest()[:16]}.obj'
    if not out.exists():
        _atomic_write(out, data)
    spec = load_object(str(out), object_id=pathlib.Path(path).stem, mass=mass)
    spec.source = path   # what is read again (user_object): the URDF, not its cached mesh
    return spec


def scene_object(object_id: str) -> ObjectSpec:
    """The object as a scene holds it: a file's under the path as given (what the nodes reading the
    scene load), a library object's under its id."""
    spec = user_object(object_id)
    if is_object_path(object_id) and spec.id != object_id:
        spec = dataclasses.replace(spec, id=object_id)
    return spec
