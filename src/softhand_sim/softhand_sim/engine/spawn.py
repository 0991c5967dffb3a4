"""Bodies created in a pybullet client: the objects (primitive compounds or convex meshes), the scenes'
static boxes, URDF objects, and the V-HACD decomposition of a mesh into convex pieces."""

from __future__ import annotations

import pathlib

from softhand_sim.engine import stdout_to_stderr
from softhand_sim.poses import Pose

with stdout_to_stderr():   # pybullet prints its banner on the C stdout
    import pybullet as pb
    import pybullet_data

_PRIMITIVES = {'box': pb.GEOM_BOX, 'sphere': pb.GEOM_SPHERE, 'cylinder': pb.GEOM_CYLINDER,
               'capsule': pb.GEOM_CAPSULE}


def data_path() -> pathlib.Path:
    """pybullet_data's folder (plane, mug, the YCB-like meshes)."""
    return pathlib.Path(pybullet_data.getDataPath())


def dynamic_body(cid: int, *, mass: float, pose: Pose, friction: float, inertia_diagonal,
                 inertia_quaternion, primitives=None, collision_mesh=None, visual_mesh=None,
                 rgba=(0.7, 0.7, 0.7, 1.0)) -> int:
    """A dynamic body with its origin at the centre of mass. Collision: ``primitives``, a list of
    (kind, size, T) with kind box (full extents), sphere (radius,), cylinder or capsule (radius, length)
    and T the 4x4 part frame in the body frame; or ``collision_mesh``, an OBJ of convex pieces. The
    principal axes of inertia are ``inertia_quaternion`` in the body frame. Returns the body id, -1
    when pybullet could not build the collision shape."""
    if primitives is not None:
        col = pb.createCollisionShapeArray(
            shapeTypes=[_PRIMITIVES[k] for k, _, _ in primitives],
            radii=[float(s[0]) if k != 'box' else 0.0 for k, s, _ in primitives],
            halfExtents=[[v / 2 for v in s] if k == 'box' else [0, 0, 0] for k, s, _ in primitives],
            lengths=[float(s[1]) if k in ('cylinder', 'capsule') else 0.0 for k, s, _ in primitives],
            collisionFramePositions=[T[:3, 3].tolist() for _, _, T in primitives],
            collisionFrameOrientations=[Pose.from_matrix(T).quaternion.tolist() for _, _, T in primitives],
            physicsClientId=cid)
    else:
        col = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(collision_mesh), physicsClientId=cid)
    if col < 0:
        return -1
    vis = -1
    if visual_mesh is not None:
        vis = pb.createVisualShape(pb.GEOM_MESH, fileName=str(visual_mesh), rgbaColor=list(rgba),
                                   physicsClientId=cid)
    body = pb.createMultiBody(baseMass=float(mass), baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                              basePosition=pose.position.tolist(), baseOrientation=pose.quaternion.tolist(),
                              baseInertialFramePosition=[0, 0, 0],
                              baseInertialFrameOrientation=list(inertia_quaternion), physicsClientId=cid)
    pb.changeDynamics(body, -1, lateralFriction=float(friction), localInertiaDiagonal=list(inertia_diagonal),
                      physicsClientId=cid)
    return body


def static_box(cid: int, half_extents, pose: Pose, friction: float, rgba) -> int:
    """A fixed box (a scene's fixture: shelf board, box wall, floor)."""
    half = [float(v) for v in half_extents]
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=list(rgba), physicsClientId=cid)
    body = pb.createMultiBody(0.0, col, vis, basePosition=list(pose.position),
                              baseOrientation=list(pose.quaternion), physicsClientId=cid)
    pb.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=cid)
    return body


def vhacd(mesh_in, mesh_out, log, resolution: int = 50000, max_vertices_per_hull: int = 32) -> None:
    """pybullet's V-HACD: ``mesh_in`` (OBJ) split into convex hulls written to ``mesh_out``."""
    with stdout_to_stderr():   # V-HACD prints its progress on the C stdout
        pb.vhacd(str(mesh_in), str(mesh_out), str(log), resolution=resolution,
                 maxNumVerticesPerCH=max_vertices_per_hull)


def spawn_primitive(cid: int, kind: str, size, mass: float, pose: Pose, friction: float = 0.8) -> int:
    """A dynamic primitive body ('box' full extents; 'cylinder' (radius, length); 'sphere' (radius,)),
    its origin at the centre of mass."""
    if kind == 'box':
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[s / 2 for s in size], physicsClientId=cid)
    elif kind == 'cylinder':
        col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=size[0], height=size[1], physicsClientId=cid)
    elif kind == 'sphere':
        col = pb.createCollisionShape(pb.GEOM_SPHERE, radius=size[0], physicsClientId=cid)
    else:
        raise ValueError(f'unknown primitive kind {kind!r} (box, cylinder, sphere)')
    body = pb.createMultiBody(baseMass=mass, baseCollisionShapeIndex=col, basePosition=pose.position.tolist(),
                              baseOrientation=pose.quaternion.tolist(), physicsClientId=cid)
    pb.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=cid)
    return body


def load_urdf_object(cid: int, path: str, pose: Pose, mass: float | None = None, inertia=None,
                     friction: float | None = None) -> int:
    """A dynamic body from a URDF file (e.g. pybullet_data's mug), optionally overriding mass/inertia."""
    body = pb.loadURDF(str(path), pose.position.tolist(), pose.quaternion.tolist(), physicsClientId=cid)
    kw = {}
    if mass is not None:
        kw['mass'] = float(mass)
    if inertia is not None:
        kw['localInertiaDiagonal'] = list(inertia)
    if friction is not None:
        kw['lateralFriction'] = float(friction)
    if kw:
        pb.changeDynamics(body, -1, physicsClientId=cid, **kw)
    return body
