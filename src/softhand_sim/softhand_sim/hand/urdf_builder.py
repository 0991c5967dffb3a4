"""A small URDF writer shared by the hand generators: links with box inertia, joints, the synergy block.

The synergy block is a ``<transmission type="softhand/AdaptiveSynergy">`` element (pybullet ignores it;
``softhand_sim.hand.model`` reads it back). Its layout:

    <transmission name="..." type="softhand/AdaptiveSynergy">
      <effort_scaling value="-0.5"/>
      <grasp_frame link="palm_link" xyz="..." rpy="..."/>   (the grasp frame H, paper Sect. 6.2)
      <actuator joint="soft_hand_synergy_joint" sigma_scaling="3.0" sigma_offset="0.0"
                tendon_force_max="4.8"/>                      (one per synergy, in order)
      <joint name="..." class="underactuated" R="r_1 ... r_na" E="1.0" rest="0.0"/>
      <joint name="..._mimic" class="matched" follows="..."/>
      <friction link="palm_link" lateral="1.6"/>              (contact friction per link)
    </transmission>
"""

from __future__ import annotations

from dataclasses import dataclass, field
from xml.sax.saxutils import quoteattr


def _f(x: float) -> str:
    return f'{float(x):.9g}'


def _v(xs) -> str:
    return ' '.join(_f(x) for x in xs)


def box_inertia(mass: float, size, inflation: float = 1.0, minimum: float = 0.0) -> tuple:
    """Diagonal inertia (ixx, iyy, izz) of a solid box, times `inflation`, each at least `minimum`."""
    x, y, z = size
    i = (mass / 12.0 * (y * y + z * z), mass / 12.0 * (x * x + z * z), mass / 12.0 * (x * x + y * y))
    return tuple(max(minimum, inflation * v) for v in i)


@dataclass
class Shape:
    kind: str                 # box | cylinder | sphere | capsule
    size: tuple               # box: full extents; cylinder/capsule: (radius, length); sphere: (radius,)
    xyz: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)

    def xml(self) -> str:
        if self.kind == 'box':
            g = f'<box size="{_v(self.size)}"/>'
        elif self.kind in ('cylinder', 'capsule'):
            g = f'<{self.kind} radius="{_f(self.size[0])}" length="{_f(self.size[1])}"/>'
        elif self.kind == 'sphere':
            g = f'<sphere radius="{_f(self.size[0])}"/>'
        else:
            raise ValueError(f'unknown collision shape kind {self.kind!r}')
        return f'<origin xyz="{_v(self.xyz)}" rpy="{_v(self.rpy)}"/><geometry>{g}</geometry>'


@dataclass
class Link:
    name: str
    mass: float
    inertia: tuple            # (ixx, iyy, izz) about the centre of mass, axes of the link frame
    com: tuple = (0.0, 0.0, 0.0)
    shapes: list = field(default_factory=list)
    color: str = '0.8 0.8 0.8 1'

    def xml(self) -> str:
        ixx, iyy, izz = self.inertia
        out = [f'  <link name={quoteattr(self.name)}>',
               f'    <inertial><origin xyz="{_v(self.com)}" rpy="0 0 0"/><mass value="{_f(self.mass)}"/>'
               f'<inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" izz="{_f(izz)}"/>'
               f'</inertial>']
        for s in self.shapes:
            out.append(f'    <visual>{s.xml()}<material name="m_{self.name}"><color rgba="{self.color}"/>'
                       f'</material></visual>')
            out.append(f'    <collision>{s.xml()}</collision>')
        out.append('  </link>')
        return '\n'.join(out)


@dataclass
class Joint:
    name: str
    parent: str
    child: str
    xyz: tuple
    rpy: tuple = (0.0, 0.0, 0.0)
    axis: tuple = (0.0, 0.0, 1.0)
    lower: float = 0.0
    upper: float = 0.0
    kind: str = 'revolute'
    effort: float = 10.0
    velocity: float = 10.0
    damping: float = 0.0

    def xml(self) -> str:
        out = [f'  <joint name={quoteattr(self.name)} type="{self.kind}">',
               f'    <parent link={quoteattr(self.parent)}/><child link={quoteattr(self.child)}/>',
               f'    <origin xyz="{_v(self.xyz)}" rpy="{_v(self.rpy)}"/>']
        if self.kind != 'fixed':
            out.append(f'    <axis xyz="{_v(self.axis)}"/>')
            out.append(f'    <limit lower="{_f(self.lower)}" upper="{_f(self.upper)}"'
                       f' effort="{_f(self.effort)}" velocity="{_f(self.velocity)}"/>')
            out.append(f'    <dynamics damping="{_f(self.damping)}" friction="0"/>')
        out.append('  </joint>')
        return '\n'.join(out)


@dataclass
class SynergyJoint:
    name: str
    cls: str                  # underactuated | matched
    R: tuple = ()             # one entry per actuator (underactuated joints)
    E: float = 1.0
    rest: float = 0.0
    follows: str = ''         # matched joints: the underactuated partner


@dataclass
class Actuator:
    joint: str
    sigma_scaling: float
    sigma_offset: float = 0.0
    tendon_force_max: float | None = None


def synergy_block(name: str, actuators: list, joints: list, effort_scaling: float,
                  grasp_frame: tuple, link_friction: dict | None = None) -> str:
    """The transmission element carrying the adaptive-synergy parameters (see module docstring).

    grasp_frame = (link, xyz, rpy): the grasp frame H in that link's frame (paper Sect. 6.2).
    """
    g_link, g_xyz, g_rpy = grasp_frame
    out = [f'  <transmission name={quoteattr(name)} type="softhand/AdaptiveSynergy">',
           f'    <effort_scaling value="{_f(effort_scaling)}"/>',
           f'    <grasp_frame link={quoteattr(g_link)} xyz="{_v(g_xyz)}" rpy="{_v(g_rpy)}"/>']
    for a in actuators:
        extra = '' if a.tendon_force_max is None else f' tendon_force_max="{_f(a.tendon_force_max)}"'
        out.append(f'    <actuator joint={quoteattr(a.joint)} sigma_scaling="{_f(a.sigma_scaling)}"'
                   f' sigma_offset="{_f(a.sigma_offset)}"{extra}/>')
    for j in joints:
        if j.cls == 'underactuated':
            out.append(f'    <joint name={quoteattr(j.name)} class="underactuated" R="{_v(j.R)}"'
                       f' E="{_f(j.E)}" rest="{_f(j.rest)}"/>')
        elif j.cls == 'matched':
            out.append(f'    <joint name={quoteattr(j.name)} class="matched"'
                       f' follows={quoteattr(j.follows)}/>')
        else:
            raise ValueError(f'unknown synergy joint class {j.cls!r}')
    for link, mu in (link_friction or {}).items():
        out.append(f'    <friction link={quoteattr(link)} lateral="{_f(mu)}"/>')
    out.append('  </transmission>')
    return '\n'.join(out)


def robot(name: str, links: list, joints: list, extra: str = '', comment: str = '') -> str:
    head = '<?xml version="1.0"?>\n'
    if comment:
        head += f'<!-- {comment} -->\n'
    body = [f'<robot name={quoteattr(name)}>'] + [lk.xml() for lk in links] + [j.xml() for j in joints]
    if extra:
        body.append(extra)
    body.append('</robot>\n')
    return head + '\n'.join(body)


def matrix_to_rpy(m) -> tuple:
    """URDF roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of a 3x3 rotation matrix."""
    import math
    pitch = math.asin(max(-1.0, min(1.0, -m[2][0])))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(m[2][1], m[2][2])
        yaw = math.atan2(m[1][0], m[0][0])
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = math.atan2(-m[0][1], m[1][1])
    return (roll, pitch, yaw)
