"""Where a viewer finds an object's visual mesh: a URI the live view serves
(softhand_sim.ros.viewer), never a path of the machine that made it. No engine, no ROS."""

from __future__ import annotations

import pathlib

from softhand_sim.world.objects import cache_dir

MESH_URI = 'package://softhand_sim/meshes/'


def mesh_uri(path) -> str:
    """The URI of a generated mesh file (one of objects.cache_dir())."""
    return MESH_URI + pathlib.Path(path).name


def mesh_asset(uri: str) -> bytes | None:
    """The bytes of a mesh_uri, or None when it names no generated mesh (nothing else is served)."""
    if not uri.startswith(MESH_URI):
        return None
    name = uri[len(MESH_URI):]
    if not name or '/' in name or '\\' in name or name.startswith('.'):
        return None
    path = cache_dir() / name
    return path.read_bytes() if path.is_file() else None
