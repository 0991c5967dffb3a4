"""The object library: procedural YCB/competition stand-ins, pybullet's data meshes and user meshes.

Every object is an :class:`ObjectSpec` in its own *object frame*, whose origin is the centre of mass
(so pybullet's inertial frame has no offset). It carries

- ``mesh``: a trimesh surface in the object frame (what the planner samples and collision-checks);
- ``parts``: the pybullet collision shape, a compound of convex pieces: exact primitives
  (box, sphere, cylinder, capsule) for the procedural objects, convex hulls for meshes (each body's
  own hull, or the pieces of a convex decomposition: softhand_sim.world.decomposition, cached);
- ``mass`` (kg) and ``friction``.

Generated files (collision OBJ files, decompositions) live in the cache directory
(``$SOFTHAND_CACHE``, else ``$XDG_CACHE_HOME/softhand``, else ``~/.cache/softhand``), never in the
source tree, keyed by the mesh hash, so :meth:`ObjectSpec.spawn` is cheap to call again.
The engine is reached only by :meth:`ObjectSpec.spawn` (through the world's boundary, either engine:
MuJoCo takes the same convex pieces as meshes) and the decomposition's V-HACD (pybullet's).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import os
import pathlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np
import trimesh

from softhand_sim.poses import Pose
from softhand_sim.world.decomposition import convex_pieces

MESH_SUFFIXES = ('.obj', '.stl', '.ply', '.dae')
MAX_FACES = 20000          # meshes above this are simplified before anything else (paper Sect. 7.2)
DEFAULT_DENSITY = 500.0    # kg/m^3 for meshes without a known mass (plausible for household objects)
MASS_RANGE = (0.01, 3.0)   # documented clamp of density-derived masses, kg
N_RANDOM_LISTED = 10       # random_urdfs listed by list_objects(); all 1000 resolve by id
SUPPORT_TOL = 1e-4         # m: hull vertices this close to a support plane carry the object
MIN_MARGIN = 1e-6          # m: a rest whose CoM projects closer than this to the support's edge tips
UPRIGHT_TILT = math.radians(2.0)      # a support this close to the mesh's -z counts as its upright
UPRIGHT_MIN_TIP = math.radians(10.0)  # ... and is used when it takes this much tilt to tip over


class ObjectError(ValueError):
    """An unknown object id, a missing or broken mesh file, or an unusable mesh."""


def cache_dir() -> pathlib.Path:
    """The directory for generated object files (created on demand)."""
    root = os.environ.get('SOFTHAND_CACHE')
    if root:
        base = pathlib.Path(root)
    else:
        xdg = os.environ.get('XDG_CACHE_HOME')
        base = (pathlib.Path(xdg) if xdg else pathlib.Path.home() / '.cache') / 'softhand'
    path = base / 'objects'
    path.mkdir(parents=True, exist_ok=True)
    return path


def _translation(x=0.0, y=0.0, z=0.0) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    t = np.eye(4)
    i, j = {'x': (1, 2), 'y': (2, 0), 'z': (0, 1)}[axis]
    t[i, i], t[i, j], t[j, i], t[j, j] = c, -s, s, c
    return t


@dataclass(frozen=True)
class Part:
    """One convex piece of an object's collision shape, in the object frame.

    kind 'box' (size = full extents x, y, z), 'sphere' (radius,), 'cylinder' / 'capsule'
    (radius, length along local z; a capsule's length is its cylindrical section), or 'convex'
    (``hull`` holds the vertices). The same size conventions as the hand's CollisionShape.
    """

    kind: str
    size: tuple
    T: np.ndarray = field(default_factory=lambda: np.eye(4))
    hull: np.ndarray | None = None

    def mesh(self) -> trimesh.Trimesh:
        if self.kind == 'box':
            return trimesh.creation.box(extents=self.size, transform=self.T)
        if self.kind == 'sphere':
            m = trimesh.creation.icosphere(subdivisions=3, radius=self.size[0])
            return m.apply_transform(self.T)
        if self.kind == 'cylinder':
            return trimesh.creation.cylinder(self.size[0], self.size[1], sections=32, transform=self.T)
        if self.kind == 'capsule':
            return trimesh.creation.capsule(self.size[1], self.size[0], count=[24, 24], transform=self.T)
        if self.kind == 'convex':
            return trimesh.Trimesh(self.hull, process=True).convex_hull
        raise ObjectError(f'unknown part kind {self.kind!r}')

    def volume(self) -> float:
        if self.kind == 'box':
            return float(np.prod(self.size))
        r = self.size[0]
        if self.kind == 'sphere':
            return 4.0 / 3.0 * math.pi * r ** 3
        if self.kind == 'cylinder':
            return math.pi * r * r * self.size[1]
        if self.kind == 'capsule':
            return math.pi * r * r * self.size[1] + 4.0 / 3.0 * math.pi * r ** 3
        return float(self.mesh().volume)

    def contains(self, points: np.ndarray, margin: float = 1e-6) -> np.ndarray:
        """Points strictly inside this part (by more than margin)."""
        inv = np.linalg.inv(self.T)
        local = points @ inv[:3, :3].T + inv[:3, 3]
        if self.kind == 'box':
            return np.all(np.abs(local) < np.asarray(self.size) / 2 - margin, axis=1)
        r = self.size[0]
        if self.kind == 'sphere':
            return np.linalg.norm(local, axis=1) < r - margin
        if self.kind == 'cylinder':
            radial = np.hypot(local[:, 0], local[:, 1]) < r - margin
            return radial & (np.abs(local[:, 2]) < self.size[1] / 2 - margin)
        if self.kind == 'capsule':
            z = np.clip(local[:, 2], -self.size[1] / 2, self.size[1] / 2)
            return np.linalg.norm(local - np.c_[0 * z, 0 * z, z], axis=1) < r - margin
        hull = self.mesh()
        offsets = np.sum(hull.face_normals * hull.triangles[:, 0], axis=1)
        return np.all(points @ hull.face_normals.T - offsets < -margin, axis=1)

    def transformed(self, t: np.ndarray) -> Part:
        hull = None if self.hull is None else self.hull @ t[:3, :3].T + t[:3, 3]
        return Part(self.kind, self.size, t @ self.T, hull)


@dataclass
class ObjectSpec:
    """One graspable object in its object frame (origin at the centre of mass).

    Attributes: ``id``, ``mass`` (kg), ``mesh`` (trimesh, object frame), ``parts`` (convex collision
    pieces), ``friction`` (lateral, pybullet), ``source`` ('procedural', 'pybullet_data' or a path),
    ``rgba``, ``kind`` (a copy's library id). ``mesh_hash`` is the sha256 of the mesh geometry and
    the parts.
    """

    id: str
    mass: float
    mesh: trimesh.Trimesh
    parts: list
    friction: float = 0.8
    source: str = 'procedural'
    rgba: tuple = (0.8, 0.6, 0.3, 1.0)
    rest_rotation: np.ndarray | None = None   # 3x3, object frame -> world at rest; None: stable pose
    _inertia: np.ndarray | None = None         # 3x3 about the CoM, object axes
    kind: str | None = None                    # a copy's library id ('ball_085#3' is a ball_085)

    @property
    def library_id(self) -> str:
        """The library object this one is (itself, or the object a copy was made of)."""
        return self.kind or self.id

    # ---- geometry ----
    @functools.cached_property
    def mesh_hash(self) -> str:
        h = hashlib.sha256()
        h.update(np.round(np.asarray(self.mesh.vertices), 9).astype('<f8').tobytes())
        h.update(np.asarray(self.mesh.faces).astype('<i8').tobytes())
        for p in self.parts:
            h.update(p.kind.encode())
            h.update(np.round(np.asarray(p.size, float), 9).astype('<f8').tobytes())
            h.update(np.round(p.T, 9).astype('<f8').tobytes())
            if p.hull is not None:
                h.update(np.round(p.hull, 9).astype('<f8').tobytes())
        return h.hexdigest()

    @property
    def extents(self) -> np.ndarray:
        return np.asarray(self.mesh.extents, dtype=float)

    def surface_points(self, n: int, seed: int = 0) -> np.ndarray:
        """n points on the outer surface, (n, 3) in the object frame; the same seed gives the same cloud.

        Area-weighted uniform sampling; for compounds of primitives, points inside another part
        are rejected so that the cloud is the union's surface, not hidden interfaces.
        """
        n = int(n)
        if n < 1:
            raise ObjectError(f'surface_points needs n >= 1, got {n}')
        rng = np.random.default_rng(seed)
        tris = np.asarray(self.mesh.triangles)
        area = np.asarray(self.mesh.area_faces)
        prob = area / area.sum()
        face_part = self._face_part
        out, have = [], 0
        for _ in range(50):
            m = int((n - have) * (1.6 if face_part is not None else 1.0)) + 16
            face = rng.choice(len(tris), size=m, p=prob)
            u, v = rng.random(m), rng.random(m)
            flip = u + v > 1.0
            u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
            t = tris[face]
            pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
            if face_part is not None:
                # drop points buried in another part (0.3 mm margin covers the tessellation's chords)
                inside = np.zeros(m, dtype=bool)
                for k, part in enumerate(self.parts):
                    other = face_part[face] != k
                    inside[other] |= part.contains(pts[other], margin=3e-4)
                pts = pts[~inside]
            out.append(pts)
            have += len(pts)
            if have >= n:
                break
        return np.concatenate(out)[:n]

    @functools.cached_property
    def _face_part(self) -> np.ndarray | None:
        """Part index of every mesh face for a compound of primitives (mesh = their concatenation)."""
        if self.source != 'procedural' or len(self.parts) < 2:
            return None
        counts = [len(q.mesh().faces) for q in self.parts]
        if sum(counts) != len(self.mesh.faces):
            return None
        return np.repeat(np.arange(len(counts)), counts)

    def inertia(self) -> np.ndarray:
        """3x3 inertia tensor about the CoM in object axes (kg m^2), scaled to ``mass``."""
        if self._inertia is None:
            self._inertia = _inertia_of_parts(self.parts, self.mass)
        return self._inertia

    def rest_pose(self) -> Pose:
        """A stable pose on the z=0 plane: the object frame (CoM) placed in the world."""
        if self.rest_rotation is None:
            self.rest_rotation = _stable_rotation(self.mesh)
        r = np.asarray(self.rest_rotation, dtype=float)
        z_min = float(np.min(np.asarray(self.mesh.vertices) @ r[2]))
        t = np.eye(4)
        t[:3, :3] = r
        t[2, 3] = -z_min
        return Pose.from_matrix(t)

    @property
    def is_ball(self) -> bool:
        """A single sphere: every turn of it is the same object."""
        return len(self.parts) == 1 and self.parts[0].kind == 'sphere'

    def grasp_frame(self, observed: Pose) -> Pose:
        """The object's frame as its grasps are planned in at ``observed`` (its world pose): that pose,
        or for a ball its centre with the rest orientation, so that a ball that rolled still gets its
        grasps from above (a turned ball is the same ball; its own frame would tilt them)."""
        if not self.is_ball:
            return observed
        return Pose(observed.position, self.rest_pose().quaternion)

    # ---- pybullet ----
    def collision_file(self) -> pathlib.Path:
        """The cached OBJ whose every 'o' block is one convex piece (pybullet builds a compound)."""
        path = cache_dir() / f'{self.id.replace("/", "_")}_{self.mesh_hash[:16]}_col.obj'
        if not path.exists():
            lines = []
            offset = 1
            for k, part in enumerate(self.parts):
                m = part.mesh()
                lines.append(f'o part{k}')
                lines += [f'v {x:.9f} {y:.9f} {z:.9f}' for x, y, z in m.vertices]
                lines += [f'f {a + offset} {b + offset} {c + offset}' for a, b, c in m.faces]
                offset += len(m.vertices)
            _atomic_write(path, '\n'.join(lines) + '\n')
        return path

    def visual_file(self) -> pathlib.Path:
        path = cache_dir() / f'{self.id.replace("/", "_")}_{self.mesh_hash[:16]}_vis.obj'
        if not path.exists():
            _atomic_write(path, trimesh.exchange.obj.export_obj(self.mesh, include_normals=False,
                                                                include_texture=False))
        return path

    def spawn(self, client_id, pose: Pose, friction: float | None = None, visual: bool = True) -> int:
        """Create the object as a dynamic body at ``pose`` (object frame in world) in a World or pybullet
        client; return its id."""
        from softhand_sim.engine import as_world  # the engine only when a world is built

        primitive = all(part.kind != 'convex' for part in self.parts)
        evals, evecs = np.linalg.eigh(self.inertia())
        if np.linalg.det(evecs) < 0:
            evecs[:, 2] *= -1.0
        body = as_world(client_id).dynamic_body(
            mass=self.mass, pose=pose,
            friction=self.friction if friction is None else friction,
            inertia_diagonal=np.maximum(evals, 1e-8).tolist(),
            inertia_quaternion=Pose.from_matrix(_hom(evecs)).quaternion.tolist(),
            primitives=[(q.kind, q.size, q.T) for q in self.parts] if primitive else None,
            collision_mesh=None if primitive else self.collision_file(),
            visual_mesh=self.visual_file() if visual else None, rgba=self.rgba)
        if body < 0:
            raise ObjectError(f'the engine could not build the collision shape of {self.id!r}')
        return body


def _hom(r: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = r
    return t


def _atomic_write(path: pathlib.Path, text: str) -> None:
    tmp = path.with_suffix(f'.{os.getpid()}.tmp')
    tmp.write_text(text)
    os.replace(tmp, path)


def _inertia_of_parts(parts: list, mass: float) -> np.ndarray:
    """Inertia about the origin (the CoM) of the parts at uniform density (overlaps counted twice)."""
    total = np.zeros((3, 3))
    vol = 0.0
    for part in parts:
        m = part.mesh()
        if m.volume <= 0:
            continue
        c = m.center_mass
        i_com = np.asarray(m.moment_inertia)   # density 1, about the part's CoM
        total += i_com + m.volume * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
        vol += m.volume
    if vol <= 0:
        return np.eye(3) * mass * 1e-4
    return total * (mass / vol)


def stable_supports(mesh: trimesh.Trimesh) -> list[tuple[np.ndarray, float, float]]:
    """The statically stable rests of a mesh on a plane, CoM at the origin: (n, height, margin) per
    support, n the outward normal of the supporting hull face (object frame), height the CoM above
    it, margin the distance from the CoM's projection to the nearest edge of the support polygon
    (vertices within SUPPORT_TOL of the plane). Sorted by normal, so the list is deterministic."""
    from scipy.spatial import ConvexHull, QhullError

    hull = mesh.convex_hull
    v = np.asarray(hull.vertices)
    normals = np.array([n / np.linalg.norm(n) for n in
                        np.unique(np.round(np.asarray(hull.face_normals), 6), axis=0)]).reshape(-1, 3)
    # (u, w) spans each support plane; the crosses row by row, as for one normal at a time
    seed = np.where(np.abs(normals[:, :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    us = np.cross(normals, seed)
    us = np.array([u / np.linalg.norm(u) for u in us]).reshape(-1, 3)
    ws = np.cross(normals, us)
    out = []
    for n, u, w in zip(normals, us, ws):
        d = v @ n
        h = float(d.max())
        on = v[d > h - SUPPORT_TOL]
        if len(on) < 3:
            continue
        flat = np.stack((on @ u, on @ w), axis=1)
        # the support polygon within MIN_MARGIN of a line through the CoM's projection (0, 0) cannot
        # carry it: a smooth mesh's many faces, skipped before qhull
        if float((flat @ _SEPARATING).max(axis=0).min()) < 0.5 * MIN_MARGIN:
            continue
        try:
            eq = ConvexHull(flat).equations
        except (QhullError, ValueError):
            continue
        margin = float(-eq[:, 2].max())       # unit normals: -offset is the CoM's distance inside
        if margin > MIN_MARGIN:
            out.append((n, h, margin))
    return out


# 8 unit directions in a support plane: a polygon whose extent along one of them stays below
# MIN_MARGIN leaves the origin within MIN_MARGIN of its edge (or outside it)
_SEPARATING = np.array([[math.cos(a) for a in np.arange(8) * math.pi / 4],
                        [math.sin(a) for a in np.arange(8) * math.pi / 4]])


def _stable_rotation(mesh: trimesh.Trimesh) -> np.ndarray:
    """Rotation (object -> world) of the rest on a plane: the mesh's own upright pose (its -z face
    down) when that is stable with a tipping angle of at least UPRIGHT_MIN_TIP, else the stable pose
    hardest to tip over (largest atan(margin / height), i.e. the widest support for its height).

    A mug modelled z-up stands on its base instead of lying on its side (the lowest rest); a shape
    with no stable upright face lies on its widest support. The support's normal is turned onto -z
    by the shortest rotation. Falls back to the identity for a degenerate hull.
    """
    supports = stable_supports(mesh)
    if not supports:
        return np.eye(3)
    down = np.array([0.0, 0.0, -1.0])
    tip = [math.atan2(m, h) for _, h, m in supports]
    upright = [k for k, (n, _, _) in enumerate(supports)
               if n @ down > math.cos(UPRIGHT_TILT) and tip[k] >= UPRIGHT_MIN_TIP]
    if upright:
        k = max(upright, key=lambda i: supports[i][0] @ down)
    else:
        # largest tipping angle; near-ties (0.1 deg) to the lower CoM, then the sorted order
        k = min(range(len(supports)), key=lambda i: (-round(math.degrees(tip[i]) * 10), supports[i][1]))
    n = supports[k][0]
    axis = np.cross(n, down)
    s, c = np.linalg.norm(axis), float(n @ down)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k_ = axis / s
    kx = np.array([[0, -k_[2], k_[1]], [k_[2], 0, -k_[0]], [-k_[1], k_[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * (kx @ kx)


# --------------------------------------------------------------------------------------------------
# Procedural objects. Sizes in metres from the YCB table in competition.md; masses are YCB's or
# plausible. Each builder returns parts in a build frame with z up at rest; make_compound moves the
# origin to the centre of mass.

def _up(z):
    return _translation(0.0, 0.0, z)


def _box(x, y, z, t=None):
    return Part('box', (x, y, z), np.eye(4) if t is None else t)


def _cyl(r, h, t=None):
    return Part('cylinder', (r, h), np.eye(4) if t is None else t)


def _caps(r, length, t=None):
    return Part('capsule', (r, length), np.eye(4) if t is None else t)


def _sphere(r, t=None):
    return Part('sphere', (r,), np.eye(4) if t is None else t)


def _ring(r_mid, wall, height, n, z0=0.0, flare=0.0):
    """A cylindrical (or flared by ``flare`` rad) wall of n boxes around z, base at z0."""
    parts = []
    chord = 2.0 * r_mid * math.tan(math.pi / n) + wall
    for k in range(n):
        a = 2.0 * math.pi * k / n
        centre = _translation(r_mid + math.sin(flare) * height / 2, 0, z0 + math.cos(flare) * height / 2)
        t = _rot('z', a) @ centre @ _rot('y', flare)
        parts.append(_box(wall, chord, height, t))
    return parts


def _mug():
    # YCB 025_mug: 80 mm across, 82 mm tall; the handle a C of 10 mm thick, 15 mm wide bars
    # protruding 30 mm from the wall (into it by 2 mm), clear hole 20 x 40 mm
    r, h, wall = 0.040, 0.082, 0.005
    reach, thick, width, z_lo, z_hi = 0.030, 0.010, 0.015, 0.018, 0.068
    parts = _ring(r - wall / 2, wall, h - wall, 12, z0=wall)
    parts.append(_cyl(r, wall, _up(wall / 2)))
    bar = reach + 0.002
    parts += [_box(bar, width, thick, _translation(r - 0.002 + bar / 2, 0, z_hi)),
              _box(bar, width, thick, _translation(r - 0.002 + bar / 2, 0, z_lo)),
              _box(thick, width, z_hi - z_lo + thick,
                   _translation(r + reach - thick / 2, 0, (z_lo + z_hi) / 2))]
    return parts


def _bowl():
    r_top, h, wall = 0.0795, 0.053, 0.005
    flare = math.radians(40.0)
    slant = (h - wall) / math.cos(flare)
    r_base = r_top - math.sin(flare) * slant
    parts = _ring(r_base, wall, slant, 16, z0=wall, flare=flare)
    parts.append(_cyl(r_base + wall, wall, _up(wall / 2)))
    return parts


def _banana():
    # an arc of capsules, 190 mm chord, 36 mm thick, curved in the xy plane
    n, chord, sag, r = 6, 0.19, 0.04, 0.018
    radius = (chord ** 2 / 4 + sag ** 2) / (2 * sag)
    half = math.asin(chord / 2 / radius)
    parts = []
    for k in range(n):
        a0 = -half + 2 * half * k / n
        a1 = -half + 2 * half * (k + 1) / n
        p0 = np.array([radius * math.sin(a0), radius * math.cos(a0), r])
        p1 = np.array([radius * math.sin(a1), radius * math.cos(a1), r])
        mid, seg = (p0 + p1) / 2, np.linalg.norm(p1 - p0)
        ang = math.atan2(p1[1] - p0[1], p1[0] - p0[0])
        t = _translation(*mid) @ _rot('z', ang) @ _rot('y', math.pi / 2)
        parts.append(_caps(r * (0.75 if k in (0, n - 1) else 1.0), seg, t))
    return parts


def _hammer():
    # lying on its side: a 350 mm handle along x, the 135 x 32 x 24 mm head across it at one end
    r = 0.0125
    handle = _cyl(r, 0.35 - 0.032, _translation(-0.016, 0, 0.016) @ _rot('y', math.pi / 2))
    head = _box(0.032, 0.135, 0.024, _translation(0.175 - 0.016, 0.0, 0.012))
    return [handle, head]


def _power_drill():
    # body 184 mm along x, a pistol grip below it and a battery pack at the grip's foot, upright
    return [_box(0.184, 0.046, 0.065, _up(0.215)),
            _cyl(0.012, 0.030, _translation(0.107, 0, 0.22) @ _rot('y', math.pi / 2)),
            _box(0.040, 0.035, 0.120, _translation(-0.040, 0, 0.123)),
            _box(0.090, 0.070, 0.063, _translation(-0.030, 0, 0.0315))]


def _large_clamp():
    # a spring clamp lying flat: two 213 mm handles in a narrow V joined at the pivot, wide jaws
    th = 0.037
    parts = []
    for s in (1, -1):
        t = _translation(0.02, s * 0.030, th / 2) @ _rot('z', s * math.radians(8))
        parts.append(_box(0.150, 0.022, th * 0.6, t))
    parts.append(_box(0.035, 0.090, th, _translation(-0.070, 0, th / 2)))          # pivot and spring
    parts.append(_box(0.050, 0.060, th * 0.8, _translation(-0.110, 0, th * 0.4)))  # jaws
    return parts


def _bottle(r, h, neck_r, neck_h):
    return [_cyl(r, h, _up(h / 2)),
            _cyl(neck_r, neck_h, _up(h + neck_h / 2))]


_PROCEDURAL = {
    # id: (builder, mass kg, rgba)
    'cracker_box': (lambda: [_box(0.158, 0.060, 0.210, _up(0.105))], 0.411, (0.9, 0.2, 0.1, 1)),
    'sugar_box': (lambda: [_box(0.089, 0.038, 0.175, _up(0.0875))], 0.514, (0.9, 0.9, 0.4, 1)),
    'pudding_box': (lambda: [_box(0.110, 0.089, 0.035, _up(0.0175))], 0.187, (0.6, 0.4, 0.2, 1)),
    'gelatin_box': (lambda: [_box(0.085, 0.073, 0.028, _up(0.014))], 0.097, (0.9, 0.3, 0.3, 1)),
    'potted_meat_can': (lambda: [_box(0.097, 0.050, 0.082, _up(0.041))], 0.370,
                        (0.2, 0.3, 0.8, 1)),
    # a thick paperback standing on its bottom edge as books stand on a shelf: 110 deep, 30 thick, 178
    # tall (a mass-market size; the APC 2015 set's book is a paperback too)
    'book': (lambda: [_box(0.110, 0.030, 0.178, _up(0.089))], 0.500, (0.2, 0.5, 0.3, 1)),
    'soap_bar': (lambda: [_box(0.090, 0.060, 0.030, _up(0.015))], 0.140, (0.95, 0.95, 0.9, 1)),
    'wood_block': (lambda: [_box(0.085, 0.085, 0.200, _up(0.1))], 0.729, (0.8, 0.6, 0.4, 1)),
    'foam_brick': (lambda: [_box(0.075, 0.050, 0.050, _up(0.025))], 0.028, (0.9, 0.1, 0.1, 1)),
    'rubiks_cube': (lambda: [_box(0.057, 0.057, 0.057, _up(0.0285))], 0.090, (0.3, 0.3, 0.9, 1)),
    'tomato_soup_can': (lambda: [_cyl(0.033, 0.101, _up(0.0505))], 0.349, (0.8, 0.1, 0.1, 1)),
    'tuna_can': (lambda: [_cyl(0.0425, 0.033, _up(0.0165))], 0.171, (0.7, 0.7, 0.7, 1)),
    'large_marker': (lambda: [_cyl(0.009, 0.121, _up(0.009) @ _rot('y', math.pi / 2))], 0.016,
                     (0.1, 0.1, 0.1, 1)),
    'mustard_bottle': (lambda: [_box(0.095, 0.058, 0.160, _up(0.08)),
                                _cyl(0.014, 0.030, _up(0.175))], 0.603, (0.95, 0.85, 0.1, 1)),
    'bleach_cleanser': (lambda: [_box(0.098, 0.065, 0.215, _up(0.1075)),
                                 _cyl(0.016, 0.035, _translation(0.02, 0, 0.2325))], 1.131,
                        (0.9, 0.9, 1.0, 1)),
    'water_bottle': (lambda: _bottle(0.0325, 0.170, 0.015, 0.040), 0.520, (0.6, 0.8, 1.0, 1)),
    'mug': (_mug, 0.118, (0.8, 0.2, 0.2, 1)),
    'bowl': (_bowl, 0.147, (0.9, 0.3, 0.3, 1)),
    'banana': (_banana, 0.066, (0.95, 0.85, 0.2, 1)),
    'hammer': (_hammer, 0.665, (0.4, 0.3, 0.2, 1)),
    'power_drill': (_power_drill, 0.895, (0.1, 0.4, 0.8, 1)),
    'large_clamp': (_large_clamp, 0.202, (0.9, 0.5, 0.1, 1)),
    'tennis_ball': (lambda: [_sphere(0.03235)], 0.058, (0.8, 1.0, 0.2, 1)),
    'baseball': (lambda: [_sphere(0.0375)], 0.148, (0.95, 0.95, 0.95, 1)),
    'softball': (lambda: [_sphere(0.048)], 0.191, (0.9, 0.9, 0.6, 1)),
    'golf_ball': (lambda: [_sphere(0.02135)], 0.046, (1, 1, 1, 1)),
    'apple': (lambda: [_sphere(0.0375)], 0.068, (0.8, 0.1, 0.1, 1)),
    'competition_ball': (lambda: [_sphere(0.05)], 1.0, (0.2, 0.6, 0.9, 1)),   # the 2016 ball task, scale 1
}
# The 2016 ball task's balls (competition.md): 7-12 cm, scale 0.7-1.2 of a 10 cm ball of 1 kg, mass
# scale^3, friction 1.0; in 5 mm steps, so a grasp database labels each size by its own trials.
BALL_DIAMETERS_MM = tuple(range(70, 121, 5))
BALL_IDS = tuple(f'ball_{d:03d}' for d in BALL_DIAMETERS_MM)
for _d, _id in zip(BALL_DIAMETERS_MM, BALL_IDS):
    _PROCEDURAL[_id] = ((lambda r=_d / 2000.0: [_sphere(r)]), (_d / 100.0) ** 3,
                        (0.2 + 0.6 * (_d - 70) / 50.0, 0.5, 0.9 - 0.6 * (_d - 70) / 50.0, 1))
_FRICTIONS = {'competition_ball': 1.0, **{k: 1.0 for k in BALL_IDS}}   # the competition's ball friction
COPY_MARK = '#'   # 'ball_085#3': copy 3 of ball_085 (a scene that holds several of one object)

# pybullet_data meshes: id -> (urdf or mesh path relative to the data dir, scale, mass kg)
_PYBULLET_DATA = {
    'pb_mug': ('objects/mug.urdf', None, 0.30),
    'pb_duck': ('duck_vhacd.urdf', None, 0.10),
    'pb_teddy': ('teddy_vhacd.urdf', None, 0.15),
    'pb_bunny': ('bunny.obj', 0.12 / 1.974674, 0.20),   # scaled to 12 cm tall
}


def make_compound(object_id: str, parts: list, mass: float, rgba) -> ObjectSpec:
    vols = np.array([q.volume() for q in parts])
    cents = np.array([q.T[:3, 3] for q in parts])
    com = (vols[:, None] * cents).sum(0) / vols.sum()   # overlaps ignored: a few % at most here
    shift = _translation(*(-com))
    parts = [q.transformed(shift) for q in parts]
    mesh = trimesh.util.concatenate([q.mesh() for q in parts])
    return ObjectSpec(object_id, float(mass), mesh, parts, rgba=tuple(rgba), rest_rotation=np.eye(3))


def list_objects() -> list[str]:
    """Ids of the library: procedural stand-ins, pybullet's named meshes and the first random_urdfs (the
    ball task's sizes, BALL_IDS, resolve by id but are not listed: a set of their own)."""
    return ([k for k in _PROCEDURAL if k not in BALL_IDS] + list(_PYBULLET_DATA)
            + [f'random_{k:03d}' for k in range(N_RANDOM_LISTED)])


@functools.lru_cache(maxsize=256)
def get_object(object_id: str) -> ObjectSpec:
    """The ObjectSpec of a library id ('mug', 'pb_duck', 'random_042', ...) or of a file path."""
    if not isinstance(object_id, str) or not object_id:
        raise ObjectError(f'object id must be a non-empty string, got {object_id!r}')
    kind, mark, copy = object_id.partition(COPY_MARK)
    if mark:
        if not kind or not copy.isdigit() or COPY_MARK in kind:
            raise ObjectError(f'a copy\'s id is a library id, {COPY_MARK!r} and a number, got {object_id!r}')
        return dataclasses.replace(get_object(kind), id=object_id, kind=kind)
    if object_id in _PROCEDURAL:
        builder, mass, rgba = _PROCEDURAL[object_id]
        spec = make_compound(object_id, builder(), mass, rgba)
        spec.friction = _FRICTIONS.get(object_id, spec.friction)
        return spec
    from softhand_sim.engine import spawn

    data = spawn.data_path()
    if object_id in _PYBULLET_DATA:
        rel, scale, mass = _PYBULLET_DATA[object_id]
        spec = load_object(data / rel, object_id=object_id, mass=mass, scale=scale)
        spec.source = 'pybullet_data'
        return spec
    if object_id.startswith('random_') and object_id[7:].isdigit() and len(object_id) == 10:
        path = data / 'random_urdfs' / object_id[7:] / f'{object_id[7:]}.urdf'
        if path.exists():
            spec = load_object(path, object_id=object_id, mass=0.1 + 0.01 * (int(object_id[7:]) % 20))
            spec.source = 'pybullet_data'
            return spec
    if pathlib.Path(object_id).suffix.lower() in (*MESH_SUFFIXES, '.urdf'):
        return load_object(object_id)
    raise ObjectError(f'unknown object id {object_id!r}; known: {", ".join(list_objects())} '
                      f'(random_000..random_999, {BALL_IDS[0]}..{BALL_IDS[-1]}, a copy such as '
                      f'{BALL_IDS[0]}{COPY_MARK}2, or a path to an OBJ/STL/PLY/DAE/URDF file)')


def _load_mesh_file(path: pathlib.Path) -> trimesh.Trimesh:
    if not path.exists():
        raise ObjectError(f'mesh file {str(path)!r} does not exist')
    try:
        mesh = trimesh.load(str(path), force='mesh', process=True)
    except Exception as exc:  # noqa: BLE001 -- any parser failure is a broken file to the caller
        raise ObjectError(f'cannot read mesh {str(path)!r}: {exc}') from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ObjectError(f'mesh {str(path)!r} has no triangles')
    v = np.asarray(mesh.vertices)
    if not np.all(np.isfinite(v)):
        raise ObjectError(f'mesh {str(path)!r} has non-finite vertices')
    mesh.remove_unreferenced_vertices()
    if mesh.area <= 0 or np.min(mesh.extents) <= 0:
        raise ObjectError(f'mesh {str(path)!r} is degenerate (zero area or flat)')
    return mesh


def _urdf_geometry(path: pathlib.Path):
    """Visual and collision (mesh path, scale (3,), origin 4x4) and the mass (or None) of the first link."""
    try:
        root = ET.parse(str(path)).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ObjectError(f'cannot parse URDF {str(path)!r}: {exc}') from exc
    link = root.find('link')
    if link is None:
        raise ObjectError(f'URDF {str(path)!r} has no link')

    def mesh_of(tag):
        el = link.find(f'{tag}/geometry/mesh')
        if el is None:
            return None, None, None
        fname = el.get('filename', '').replace('package://', '')
        scale = np.array([float(s) for s in el.get('scale', '1 1 1').split()])
        origin = link.find(f'{tag}/origin')
        t = np.eye(4)
        if origin is not None:
            t = _translation(*[float(s) for s in origin.get('xyz', '0 0 0').split()])
            r, pch, yw = [float(s) for s in origin.get('rpy', '0 0 0').split()]
            t = t @ _rot('z', yw) @ _rot('y', pch) @ _rot('x', r)
        return path.parent / fname, scale, t

    vis, vscale, vt = mesh_of('visual')
    col, cscale, ct = mesh_of('collision')
    if vis is None and col is None:
        raise ObjectError(f'URDF {str(path)!r} has no mesh geometry (only mesh URDFs are supported)')
    mass_el = link.find('inertial/mass')
    mass = float(mass_el.get('value')) if mass_el is not None else None
    return (vis or col, vscale if vis else cscale, vt if vis else ct,
            col or vis, cscale if col else vscale, ct if col else vt, mass)


def simplify_mesh(mesh: trimesh.Trimesh, max_faces: int = MAX_FACES) -> trimesh.Trimesh:
    """Vertex-clustering simplification (Rossignac-Borrel) to at most about max_faces triangles.

    Vertices are merged per cubic cell; the cell grows until the face budget holds. Cheap and
    deterministic; good enough for sampling the surface and for convex decomposition.
    """
    if len(mesh.faces) <= max_faces:
        return mesh
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    cell = float(np.max(mesh.extents)) / math.sqrt(max_faces / 2.0)
    for _ in range(30):
        key = np.floor((v - v.min(0)) / cell).astype(np.int64)
        _, inverse = np.unique(key, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        nv = np.zeros((inverse.max() + 1, 3))
        np.add.at(nv, inverse, v)
        nv /= np.bincount(inverse)[:, None]
        nf = inverse[f]
        keep = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
        nf = np.unique(np.sort(nf[keep], axis=1), axis=0, return_index=True)[1]
        faces = inverse[f][keep][np.sort(nf)]
        if len(faces) <= max_faces:
            out = trimesh.Trimesh(nv, faces, process=True)
            out.remove_unreferenced_vertices()
            return out
        cell *= 1.2
    raise ObjectError('mesh simplification did not reach the face budget')


def _convex_parts(col_mesh: trimesh.Trimesh, key: str) -> list:
    """The collision mesh's convex pieces (softhand_sim.world.decomposition), as Parts."""
    return [Part('convex', (), hull=v) for v in convex_pieces(col_mesh, key, cache_dir())]


def load_object(path_or_id, *, object_id: str | None = None, mass: float | None = None,
                scale: float | None = None, density: float = DEFAULT_DENSITY,
                friction: float = 0.8, max_faces: int = MAX_FACES) -> ObjectSpec:
    """An ObjectSpec from a library id or a mesh/URDF file (OBJ, STL, PLY, DAE, URDF).

    The mesh is simplified above ``max_faces``, re-centred on its centre of mass (of the mesh if
    watertight, else of its convex hull); ``mass`` defaults to the URDF's mass, else density x volume
    clamped to MASS_RANGE. Raises ObjectError for a missing or broken file.
    """
    path = pathlib.Path(str(path_or_id))
    suffix = path.suffix.lower()
    if suffix not in (*MESH_SUFFIXES, '.urdf'):
        return get_object(str(path_or_id))
    if not path.exists():
        raise ObjectError(f'object file {str(path)!r} does not exist')
    if suffix == '.urdf':
        vis, vscale, vt, col, cscale, ct, urdf_mass = _urdf_geometry(path)
        mesh = _load_mesh_file(vis).apply_transform(vt @ np.diag([*vscale, 1.0]))
        col_mesh = _load_mesh_file(col).apply_transform(ct @ np.diag([*cscale, 1.0]))
        if mass is None and urdf_mass is not None and urdf_mass > 0:
            mass = urdf_mass
    else:
        mesh = _load_mesh_file(path)
        col_mesh = mesh.copy()
    if scale is not None:
        if not (np.isfinite(scale) and scale > 0):
            raise ObjectError(f'scale must be a positive number, got {scale!r}')
        mesh.apply_scale(scale)
        col_mesh.apply_scale(scale)
    mesh = simplify_mesh(mesh, max_faces)
    col_mesh = simplify_mesh(col_mesh, max_faces)
    solid = mesh if (mesh.is_watertight and mesh.volume > 0) else mesh.convex_hull
    com = np.asarray(solid.center_mass)
    shift = _translation(*(-com))
    mesh = mesh.copy().apply_transform(shift)
    col_mesh = col_mesh.copy().apply_transform(shift)
    if mass is None:
        mass = float(np.clip(density * abs(solid.volume), *MASS_RANGE))
    if not (np.isfinite(mass) and mass > 0):
        raise ObjectError(f'mass must be a positive number, got {mass!r}')
    key = hashlib.sha256(np.round(np.asarray(col_mesh.vertices), 9).tobytes()
                         + np.asarray(col_mesh.faces).astype('<i8').tobytes()).hexdigest()
    parts = _convex_parts(col_mesh, key)
    oid = object_id or path.stem
    return ObjectSpec(oid, float(mass), mesh, parts, friction=friction, source=str(path),
                      rgba=(0.7, 0.7, 0.7, 1.0), rest_rotation=None)
