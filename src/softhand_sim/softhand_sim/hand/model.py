"""Load an underactuated hand from any URDF that carries the adaptive-synergy block.

``load_hand_model(urdf_path) -> HandModel``: joints, links, collision shapes, the synergy parameters
(R, E, q_rest, scaling, joint classes, matched-to-underactuated map), per-link friction and the grasp
frame H, plus pure-numpy forward kinematics. No pybullet, no rclpy. The block format is documented in
``softhand_sim.hand.urdf_builder``.
"""

from __future__ import annotations

import hashlib
import math
import pathlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from softhand_sim.hand.synergy import AdaptiveSynergy

SYNERGY_TYPE = 'softhand/AdaptiveSynergy'


class HandModelError(ValueError):
    """A URDF that cannot be read as a hand (missing synergy block, unknown joints, bad numbers)."""


@dataclass(frozen=True)
class CollisionShape:
    link: str
    kind: str             # 'box' | 'capsule' | 'sphere' | 'cylinder'
    size: tuple           # box: full extents; capsule/cylinder: (radius, length along local z); sphere: (r,)
    T_base_shape: np.ndarray


@dataclass
class JointInfo:
    name: str
    type: str
    parent: str
    child: str
    T_origin: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    damping: float


@dataclass
class LinkInfo:
    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray   # 3x3 about the COM
    shapes: list = field(default_factory=list)   # (kind, size, T_link_shape)


def rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def axis_angle_matrix(axis, angle: float) -> np.ndarray:
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def _floats(text, n, what):
    try:
        v = [float(x) for x in (text or '').split()]
    except ValueError as e:
        raise HandModelError(f'{what}: not numbers: {text!r}') from e
    if len(v) != n or not all(math.isfinite(x) for x in v):
        raise HandModelError(f'{what}: expected {n} finite numbers, got {text!r}')
    return v


def _origin(el, what) -> np.ndarray:
    t = np.eye(4)
    o = el.find('origin') if el is not None else None
    if o is not None:
        t[:3, :3] = rpy_matrix(_floats(o.get('rpy', '0 0 0'), 3, f'{what} rpy'))
        t[:3, 3] = _floats(o.get('xyz', '0 0 0'), 3, f'{what} xyz')
    return t


class HandModel:
    """A hand read from URDF. See module docstring; attributes are documented inline."""

    def __init__(self, urdf_path, text: str | None = None):
        """text: the URDF itself (e.g. a robot_description message), read from urdf_path when None."""
        self.urdf_path = pathlib.Path(urdf_path)
        if text is None:
            try:
                text = self.urdf_path.read_text()
            except OSError as e:
                raise HandModelError(f'cannot read hand URDF {self.urdf_path}: {e}') from e
        self.params_hash = hashlib.sha256(text.encode()).hexdigest()
        try:
            root = ET.fromstring(text)
        except ET.ParseError as e:
            raise HandModelError(f'{self.urdf_path}: not valid XML: {e}') from e
        self.name = root.get('name', self.urdf_path.stem)
        self.links: dict[str, LinkInfo] = {}
        for el in root.findall('link'):
            self.links[el.get('name')] = self._parse_link(el)
        self.joints: dict[str, JointInfo] = {}
        for el in root.findall('joint'):
            self.joints[el.get('name')] = self._parse_joint(el)
        children = {j.child for j in self.joints.values()}
        roots = [n for n in self.links if n not in children]
        if len(roots) != 1:
            raise HandModelError(f'{self.urdf_path}: expected one root link, found {roots}')
        self.base_link = roots[0]
        self._order = self._topological()
        self._parse_synergy(root)

    # ---- parsing -------------------------------------------------------------------------------------
    def _parse_link(self, el) -> LinkInfo:
        name = el.get('name')
        mass, com, inertia = 0.0, np.zeros(3), np.zeros((3, 3))
        ine = el.find('inertial')
        if ine is not None:
            m = ine.find('mass')
            mass = float(m.get('value', 0.0)) if m is not None else 0.0
            com = _origin(ine, f'link {name} inertial')[:3, 3]
            i = ine.find('inertia')
            if i is not None:
                g = {k: float(i.get(k, 0.0)) for k in ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz')}
                inertia = np.array([[g['ixx'], g['ixy'], g['ixz']], [g['ixy'], g['iyy'], g['iyz']],
                                    [g['ixz'], g['iyz'], g['izz']]])
        shapes = []
        for col in el.findall('collision'):
            geo = col.find('geometry')
            if geo is None or len(geo) == 0:
                continue
            g = geo[0]
            t = _origin(col, f'link {name} collision')
            if g.tag == 'box':
                size = tuple(_floats(g.get('size'), 3, f'link {name} box size'))
            elif g.tag in ('cylinder', 'capsule'):
                size = (float(g.get('radius')), float(g.get('length')))
            elif g.tag == 'sphere':
                size = (float(g.get('radius')),)
            else:
                raise HandModelError(f'link {name}: collision geometry {g.tag!r} is not box/cylinder/'
                                     f'capsule/sphere')
            shapes.append((g.tag, size, t))
        return LinkInfo(name, mass, com, inertia, shapes)

    def _parse_joint(self, el) -> JointInfo:
        name, kind = el.get('name'), el.get('type')
        parent, child = el.find('parent').get('link'), el.find('child').get('link')
        if parent not in self.links or child not in self.links:
            raise HandModelError(f'joint {name}: unknown parent/child link {parent!r}/{child!r}')
        axis = np.array(_floats(el.find('axis').get('xyz'), 3, f'joint {name} axis')) \
            if el.find('axis') is not None else np.array([1.0, 0.0, 0.0])
        n = np.linalg.norm(axis)
        if kind != 'fixed' and n < 1e-9:
            raise HandModelError(f'joint {name}: zero axis')
        axis = axis / n if n > 0 else axis
        lim = el.find('limit')
        lo = float(lim.get('lower', 0.0)) if lim is not None else 0.0
        hi = float(lim.get('upper', 0.0)) if lim is not None else 0.0
        if kind == 'continuous':
            lo, hi = -math.inf, math.inf
        dyn = el.find('dynamics')
        damping = float(dyn.get('damping', 0.0)) if dyn is not None else 0.0
        return JointInfo(name, kind, parent, child, _origin(el, f'joint {name}'), axis, lo, hi, damping)

    def _topological(self) -> list:
        by_parent = {}
        for j in self.joints.values():
            by_parent.setdefault(j.parent, []).append(j)
        order, stack = [], [self.base_link]
        while stack:
            link = stack.pop()
            for j in reversed(by_parent.get(link, [])):
                order.append(j)
                stack.append(j.child)
        return order

    def _parse_synergy(self, root) -> None:
        blocks = [t for t in root.findall('transmission') if t.get('type') == SYNERGY_TYPE]
        if len(blocks) != 1:
            raise HandModelError(f'{self.urdf_path}: expected one <transmission type="{SYNERGY_TYPE}">, '
                                 f'found {len(blocks)}')
        blk = blocks[0]
        es = blk.find('effort_scaling')
        self.effort_scaling = float(es.get('value')) if es is not None else -1.0
        acts = blk.findall('actuator')
        if not acts:
            raise HandModelError('synergy block has no <actuator>')
        self.actuated = [a.get('joint') for a in acts]
        for a in self.actuated:
            if a not in self.joints:
                raise HandModelError(f'synergy actuator joint {a!r} is not a joint of the URDF')
        self.synergy_joint = self.actuated[0]
        self.sigma_scaling = np.array([float(a.get('sigma_scaling', 1.0)) for a in acts])
        self.sigma_offset = np.array([float(a.get('sigma_offset', 0.0)) for a in acts])
        caps = [a.get('tendon_force_max') for a in acts]
        self.tendon_force_max = None if any(c is None for c in caps) else np.array([float(c) for c in caps])
        self.underactuated, self.matched, self.matched_to = [], [], {}
        R_cols, E, q_rest = [], [], []
        for j in blk.findall('joint'):
            name, cls = j.get('name'), j.get('class')
            if name not in self.joints:
                raise HandModelError(f'synergy block names unknown joint {name!r}')
            if cls == 'underactuated':
                self.underactuated.append(name)
                R_cols.append(_floats(j.get('R'), len(acts), f'joint {name} R'))
                E.append(float(j.get('E', 1.0)))
                q_rest.append(float(j.get('rest', 0.0)))
            elif cls == 'matched':
                self.matched.append(name)
                self.matched_to[name] = j.get('follows')
            else:
                raise HandModelError(f'joint {name}: unknown synergy class {cls!r}')
        for m, u in self.matched_to.items():
            if u not in self.underactuated:
                raise HandModelError(f'matched joint {m} follows {u!r}, which is not underactuated')
        if not self.underactuated:
            raise HandModelError('synergy block has no underactuated joint')
        self.R = np.array(R_cols).T                     # (n_a, n_u)
        self.E = np.diag(E)
        self.q_rest = np.array(q_rest)
        # m_to_u[i] = index in `underactuated` of the partner of matched[i] (a 2016 fault: done by position)
        self.m_to_u = np.array([self.underactuated.index(self.matched_to[m]) for m in self.matched],
                               dtype=int)
        self.limits = {n: (j.lower, j.upper) for n, j in self.joints.items() if j.type != 'fixed'}
        self.lower_u = np.array([self.limits[n][0] for n in self.underactuated])
        self.upper_u = np.array([self.limits[n][1] for n in self.underactuated])
        self.link_friction = {f.get('link'): float(f.get('lateral')) for f in blk.findall('friction')}
        self.synergy = AdaptiveSynergy(self.R, self.E, self.q_rest, self.sigma_scaling, self.sigma_offset,
                                       self.effort_scaling)
        gf = blk.find('grasp_frame')
        if gf is None:
            raise HandModelError('synergy block has no <grasp_frame>')
        t = np.eye(4)
        t[:3, :3] = rpy_matrix(_floats(gf.get('rpy', '0 0 0'), 3, 'grasp_frame rpy'))
        t[:3, 3] = _floats(gf.get('xyz', '0 0 0'), 3, 'grasp_frame xyz')
        g_link = gf.get('link', self.base_link)
        if g_link not in self.links:
            raise HandModelError(f'grasp_frame link {g_link!r} is not a link')
        self.T_base_grasp = self.forward_kinematics()[g_link] @ t

    # ---- kinematics ----------------------------------------------------------------------------------
    @property
    def kinematic_joints(self) -> list:
        """Every joint (JointInfo, fixed ones too), parents before children."""
        return list(self._order)

    @property
    def movable_joints(self) -> list:
        """Names of the non-fixed joints in kinematic (depth-first) order."""
        return [j.name for j in self._order if j.type != 'fixed']

    @property
    def mass(self) -> float:
        return float(sum(lk.mass for lk in self.links.values()))

    def full_configuration(self, q: dict | None = None) -> dict:
        """Every movable joint's angle: given values (clamped to limits), matched joints following their
        partner unless given, the rest at q_rest (underactuated) or 0 clamped into limits."""
        q = dict(q or {})
        for n in q:
            if n not in self.limits:
                raise HandModelError(f'unknown joint {n!r}')
        out = {}
        rest = dict(zip(self.underactuated, self.q_rest))
        for n in self.movable_joints:
            v = float(q[n]) if n in q else (float(q[self.matched_to[n]]) if n in self.matched_to and
                                            self.matched_to[n] in q else rest.get(n, 0.0))
            if not math.isfinite(v):
                raise HandModelError(f'joint {n}: non-finite angle {v}')
            lo, hi = self.limits[n]
            out[n] = min(max(v, lo), hi)
        return out

    def forward_kinematics(self, q: dict | None = None) -> dict:
        """{link: 4x4 pose in the base link frame} for configuration q (see full_configuration)."""
        qf = self.full_configuration(q) if q is not None or hasattr(self, 'underactuated') else {}
        frames = {self.base_link: np.eye(4)}
        for j in self._order:
            t = frames[j.parent] @ j.T_origin
            a = qf.get(j.name, 0.0)
            if j.type in ('revolute', 'continuous') and a != 0.0:
                m = np.eye(4)
                m[:3, :3] = axis_angle_matrix(j.axis, a)
                t = t @ m
            elif j.type == 'prismatic' and a != 0.0:
                m = np.eye(4)
                m[:3, 3] = j.axis * a
                t = t @ m
            frames[j.child] = t
        return frames

    def collision_geometry(self, q: dict | None = None) -> list:
        """Collision shapes in the base link frame at q (None = rest/open)."""
        frames = self.forward_kinematics(q)
        return [CollisionShape(name, kind, size, frames[name] @ t)
                for name, lk in self.links.items() for kind, size, t in lk.shapes]

    def extent_points(self, sigmas=(0.0, 1.0)) -> np.ndarray:
        """(N, 3) corners, in the grasp frame H, of the collision shapes' bounding boxes at the free
        closures of ``sigmas`` (default: open and closed): how far the hand reaches in any direction
        (e.g. above H, for the room a raised hand needs)."""
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
        T_grasp_base = np.linalg.inv(np.asarray(self.T_base_grasp, dtype=float))
        out = []
        for sigma in sigmas:
            for sh in self.collision_geometry(self.free_closure(sigma)):
                size = np.asarray(sh.size, dtype=float)
                if sh.kind == 'box':
                    half = 0.5 * size
                elif sh.kind == 'sphere':
                    half = np.full(3, size[0])
                else:   # capsule / cylinder: radius, length along local z
                    cap = size[0] if sh.kind == 'capsule' else 0.0
                    half = np.array([size[0], size[0], 0.5 * size[1] + cap])
                T = T_grasp_base @ np.asarray(sh.T_base_shape, dtype=float)
                out.append((signs * half) @ T[:3, :3].T + T[:3, 3])
        return np.concatenate(out)

    # ---- synergy -------------------------------------------------------------------------------------
    def free_closure(self, sigma) -> dict:
        """{joint: angle} at the free equilibrium q_rest + D s (eq. 5, no contact), clamped to limits;
        matched joints equal their partner. sigma is clamped to [0, 1] (NaN raises)."""
        s = np.asarray(sigma, dtype=float)
        if not np.all(np.isfinite(s)):
            raise HandModelError(f'sigma must be finite, got {sigma!r}')
        q_u = self.synergy.free_closure(np.clip(s, 0.0, 1.0))
        q_u = np.clip(q_u, self.lower_u, self.upper_u)
        out = dict(zip(self.underactuated, map(float, q_u)))
        for m, u in self.matched_to.items():
            lo, hi = self.limits[m]
            out[m] = min(max(out[u], lo), hi)
        return out

    def __repr__(self) -> str:
        return (f'HandModel({self.name!r}, n_a={len(self.actuated)}, n_u={len(self.underactuated)}, '
                f'n_m={len(self.matched)}, mass={self.mass:.3f} kg)')


def load_hand_model(urdf_path) -> HandModel:
    """Parse a hand URDF carrying the adaptive-synergy block (a hand name is accepted too)."""
    from softhand_sim.hand import HAND_NAMES, hand_urdf_path
    if isinstance(urdf_path, str) and urdf_path in HAND_NAMES:
        return HandModel(hand_urdf_path(urdf_path))
    return HandModel(urdf_path)
