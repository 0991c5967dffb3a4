"""Bodies spawned into a MuJoCo world's MjSpec: planes, fixtures, primitives, spawn.dynamic_body's
compounds and convex-piece OBJ meshes, one-link URDF objects, and the hand's geoms (MujocoSpawning, a
part of MujocoWorld). Every geom has condim 3 and the contact settings below; world geoms touch
everything, hand geoms only the world (pybullet's self-collision is off too). Friction coefficients
are combined as pybullet combines them (mujoco_friction), applied before each compile.
"""

from __future__ import annotations

import pathlib
import xml.etree.ElementTree as ET

import mujoco as mj
import numpy as np

from softhand_sim.engine import mujoco_friction as friction_rule
from softhand_sim.poses import Pose

WORLD_CONTYPE, WORLD_CONAFFINITY = 1, 3   # world bodies touch everything
HAND_CONTYPE, HAND_CONAFFINITY = 2, 1     # hand geoms touch the world, never the hand
TORSION_FRICTION, ROLLING_FRICTION = 0.005, 0.0001   # MuJoCo's defaults (unused at condim 3)
# contact time constant 5 ms (the palm weld's): with MuJoCo's default 20 ms the phalanges sank 8-11 mm into
# the grasped objects (the links weigh grams, and a soft contact's stiffness scales with the mass it
# moves); 5 ms keeps it near 2 mm and lifted 12 of 12 of the bench grid. The default solimp.
CONTACT_SOLREF = (0.005, 1.0)
CONTACT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)

_TYPES = {'box': mj.mjtGeom.mjGEOM_BOX, 'sphere': mj.mjtGeom.mjGEOM_SPHERE,
          'cylinder': mj.mjtGeom.mjGEOM_CYLINDER, 'capsule': mj.mjtGeom.mjGEOM_CAPSULE,
          'plane': mj.mjtGeom.mjGEOM_PLANE, 'mesh': mj.mjtGeom.mjGEOM_MESH}


def wxyz(q) -> list:
    """(x, y, z, w) -> [w, x, y, z] (MuJoCo's order)."""
    return [float(q[3]), float(q[0]), float(q[1]), float(q[2])]


def xyzw(q) -> tuple:
    """[w, x, y, z] -> (x, y, z, w) (the project's order)."""
    return (float(q[1]), float(q[2]), float(q[3]), float(q[0]))


def obj_pieces(path) -> list:
    """The 'o' blocks of an OBJ file as (vertices, faces) with faces indexing the block's own vertices:
    each block is one convex piece (V-HACD output, the cached decompositions, pybullet's mug)."""
    verts, blocks = [], [[]]
    for line in pathlib.Path(path).read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == 'v':
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == 'o' and blocks[-1]:
            blocks.append([])
        elif parts[0] == 'f':
            idx = [int(p.split('/')[0]) for p in parts[1:]]
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
            blocks[-1] += [(idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1)]
    out = []
    for faces in blocks:
        used = sorted({i for f in faces for i in f})
        if len(used) < 4:
            continue
        local = {i: k for k, i in enumerate(used)}
        out.append((np.array([verts[i] for i in used]), [[local[i] for i in f] for f in faces]))
    return out


class _Body:
    """One spawned body: its MjSpec name, whether it is free, its inertial frame in its own frame."""

    def __init__(self, name: str, free: bool, local_inertial: Pose | None = None):
        self.name, self.free = name, free
        self.local_inertial = local_inertial          # None: the inertial frame is the body frame
        self.geoms = []                               # geom names
        self.qadr = self.dadr = self.bid = -1

class MujocoSpawning:
    """The spawning half of MujocoWorld: it edits self.spec, registers each body under a new handle
    (self._handle(), self._bodies) and marks the model for recompiling (self._dirty)."""

    def _geom(self, parent, handle: int, kind: str, size, friction: float, pos=(0, 0, 0),
              quat=(0, 0, 0, 1), contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY, name=None,
              role: str = friction_rule.BODY, **kw):
        """A geom of a spawned body: kind box (full extents), sphere (r,), cylinder / capsule (r, length)
        as pybullet takes them, plane, or mesh (meshname given); role as mujoco_friction names it."""
        if kind == 'box':
            size = [s / 2 for s in size]
        elif kind in ('cylinder', 'capsule'):
            size = [size[0], size[1] / 2, 0.0]
        elif kind == 'sphere':
            size = [size[0], 0.0, 0.0]
        name = name or f'g{handle}_{len(self._bodies[handle].geoms)}'
        g = parent.add_geom(name=name, type=_TYPES[kind], size=list(size) + [0.0] * (3 - len(size)),
                            pos=list(map(float, pos)), quat=wxyz(quat), condim=3,
                            friction=[float(friction), TORSION_FRICTION, ROLLING_FRICTION],
                            contype=contype, conaffinity=conaffinity, solref=list(CONTACT_SOLREF),
                            solimp=list(CONTACT_SOLIMP), **kw)
        self._bodies[handle].geoms.append(name)
        self._friction_geoms.append((friction_rule.FrictionGeom(name, role, handle, float(friction)), g))
        return g

    def _apply_friction(self) -> None:
        """Every geom's MuJoCo friction and priority, and the explicit pairs not yet in the spec, for
        pybullet's product rule (mujoco_friction); before each compile."""
        geoms = [fg for fg, _ in self._friction_geoms]
        mu_ref = friction_rule.reference_friction(geoms)
        settings = friction_rule.geom_settings(geoms, mu_ref)
        for (_, mu, priority), (_, g) in zip(settings, self._friction_geoms):
            g.friction = [mu, TORSION_FRICTION, ROLLING_FRICTION]
            g.priority = priority
        for a, b, mu in friction_rule.explicit_pairs(geoms, mu_ref):
            if (a, b) not in self._friction_pairs:
                self._friction_pairs.add((a, b))
                self.spec.add_pair(geomname1=a, geomname2=b, condim=3,
                                   friction=[mu, mu, TORSION_FRICTION, ROLLING_FRICTION, ROLLING_FRICTION],
                                   solref=list(CONTACT_SOLREF), solimp=list(CONTACT_SOLIMP))

    def _free_body(self, pose: Pose, inertial: Pose | None = None):
        h = self._handle()
        name = f'b{h}'
        body = self.spec.worldbody.add_body(name=name, pos=pose.position.tolist(), quat=wxyz(pose.quaternion))
        body.add_freejoint(name=f'{name}_free')
        self._bodies[h] = _Body(name, True, inertial)
        self._dirty = True
        return h, body

    def load_plane(self, friction: float = 0.5) -> int:
        h = self._handle()
        self._bodies[h] = _Body(f'plane{h}', False)
        self._geom(self.spec.worldbody, h, 'plane', [0.0, 0.0, 1.0], friction, role=friction_rule.STATIC)
        self._dirty = True
        return h

    def static_box(self, half_extents, pose: Pose, friction: float, rgba) -> int:
        h = self._handle()
        self._bodies[h] = _Body(f'fixture{h}', False)
        self._geom(self.spec.worldbody, h, 'box', [2.0 * float(v) for v in half_extents], friction,
                   pose.position.tolist(), pose.quaternion.tolist(), rgba=list(rgba),
                   role=friction_rule.STATIC)
        self._dirty = True
        return h

    def spawn_primitive(self, kind: str, size, mass: float, pose: Pose, friction: float = 0.8) -> int:
        """A dynamic primitive (pybullet's sizes), inertia from its shape and mass, origin at the COM."""
        if kind not in ('box', 'cylinder', 'sphere'):
            raise ValueError(f'unknown primitive kind {kind!r} (box, cylinder, sphere)')
        h, body = self._free_body(pose)
        self._geom(body, h, kind, size, friction, mass=float(mass))
        return h

    def dynamic_body(self, *, mass: float, pose: Pose, friction: float, inertia_diagonal,
                     inertia_quaternion, primitives=None, collision_mesh=None, visual_mesh=None,
                     rgba=(0.7, 0.7, 0.7, 1.0)) -> int:
        """spawn.dynamic_body's body: primitives (kind, size, T) or the convex pieces of an OBJ as meshes,
        the principal inertia given (body origin at the centre of mass)."""
        h, body = self._free_body(pose, Pose((0.0, 0.0, 0.0), inertia_quaternion))
        body.mass = float(mass)
        body.ipos = [0.0, 0.0, 0.0]           # set it: an unset ipos takes the body's pos
        body.inertia = [float(v) for v in inertia_diagonal]
        body.iquat = wxyz(inertia_quaternion)
        body.explicitinertial = True
        if primitives is not None:
            for kind, size, t in primitives:
                p = Pose.from_matrix(t)
                self._geom(body, h, kind, size, friction, p.position.tolist(), p.quaternion.tolist(),
                           rgba=list(rgba))
        else:
            self._mesh_geoms(body, h, collision_mesh, friction, 1.0, rgba)
        return h

    def _mesh_geoms(self, body, h: int, path, friction: float, scale: float, rgba) -> None:
        for k, (v, f) in enumerate(obj_pieces(path)):
            mesh = self.spec.add_mesh(name=f'm{h}_{k}', uservert=(v * scale).reshape(-1).tolist(),
                                      userface=[i for tri in f for i in tri],
                                      inertia=mj.mjtMeshInertia.mjMESH_INERTIA_CONVEX)
            self._geom(body, h, 'mesh', [0.0, 0.0, 0.0], friction, meshname=mesh.name, rgba=list(rgba),
                       mass=0.0)

    def load_urdf_object(self, path: str, pose: Pose, mass=None, inertia=None, friction=None) -> int:
        """A one-link object URDF (pybullet_data's mug): its collision meshes / primitives, inertial and
        lateral friction, optionally overridden; pose is the link frame, as pybullet's loadURDF."""
        root = ET.parse(path).getroot()
        link = root.find('link')
        base = pathlib.Path(path).parent
        ine = link.find('inertial')
        com = [float(x) for x in ine.find('origin').get('xyz', '0 0 0').split()] if ine is not None and \
            ine.find('origin') is not None else [0.0, 0.0, 0.0]
        m = float(ine.find('mass').get('value')) if ine is not None else 1.0
        i_el = ine.find('inertia') if ine is not None else None
        diag = [float(i_el.get(k)) for k in ('ixx', 'iyy', 'izz')] if i_el is not None else [1e-4] * 3
        fr = link.find('contact/lateral_friction')
        mu = float(friction) if friction is not None else (float(fr.get('value')) if fr is not None else 0.5)
        h, body = self._free_body(pose, Pose(com))
        body.mass = float(mass) if mass is not None else m
        body.inertia = [float(v) for v in (inertia if inertia is not None else diag)]
        body.ipos = com
        body.explicitinertial = True
        for col in link.findall('collision'):
            geo = col.find('geometry')[0]
            if geo.tag == 'mesh':
                scale = float(geo.get('scale', '1 1 1').split()[0])
                self._mesh_geoms(body, h, base / geo.get('filename'), mu, scale, (0.7, 0.7, 0.7, 1.0))
            else:
                raise ValueError(f'{path}: collision {geo.tag!r} is not supported on MuJoCo yet')
        return h

    def add_hand_geom(self, body, h: int, kind, size, friction, pos, quat, name) -> None:
        """A hand link's collision shape (called by MujocoHand)."""
        self._geom(body, h, kind, size, friction, pos, quat, HAND_CONTYPE, HAND_CONAFFINITY, name=name,
                   role=friction_rule.HAND)
