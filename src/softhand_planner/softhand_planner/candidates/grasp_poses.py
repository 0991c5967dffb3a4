"""Candidate hand poses from MVBBs (paper Sect. 6.2-6.3). Pure numpy + fcl, no rclpy.

A candidate is the pose of the grasp frame H in the object frame (position + quaternion x, y, z, w,
softhand_sim.poses). For a box: hand x along the box's longest side; hand z along the box axis at the
smallest angle to the approach direction (or, when that is the longest axis, to the vector from the box
centre to the object centroid); y = z x x. H sits ``offset`` (5 mm) outside the face, measured from the
box centre (not the point mean, a 2016 fault), and a mirrored pose faces the opposite side. Variations
translate by x_t along and rotate by alpha_t about the box's longest axis (through its centre): first
the collision-free interval of each around the base pose (scanned outward at 1 mm and 1 deg), then
uniform random draws inside it until ``samples_per_box`` collision-free poses are found.

Added to the paper's rules (each one recorded on the Candidate, see ``candidates``): the support plane
at the rest pose (no pose whose open hand cuts it: a side pose of a short object is lifted clear while
H stays below the box's top; a lost face is replaced by the third axis's faces),
a standoff that backs a pose off along -z until the open hand clears the object (the SoftHand's thumb
stands 15 mm proud of the palm, so at 5 mm every face wider than the thumb collided and only poses
slid off the box's end, into the ground, were left), rolls of the hand about its approach axis, a
finger shift that puts the box centre between the fingers and the thumb (or, at 6.5 cm, a thin side
under the finger roots: the pinch), and the pinch face: when the approach runs along a box's longest
side (a tall box from above) the paper's x_H cannot lie across it and its frames are the box's sides
only, so a frame with z_H onto the end face and x_H along the second side is added (``pinch_frame``);
a pinch 7-10 cm across gets a finger shift of its own (WIDE_PINCH), and a rod (ROD_WIDTH) its
quarter rolls first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from softhand_planner.candidates import mvbb
from softhand_planner.candidates.collision import HandCollider, Target
from softhand_sim.poses import Pose

ALPHA_MAX = math.radians(40.0)   # the 2015 tools' rotation range
X_STEP = 0.001                   # m, range scan step
ALPHA_STEP = math.radians(1.0)
MAX_STANDOFF = 0.03              # m, how far a nominal pose may back off along -z to clear the object
# m, box centre toward the fingers along y_H (0 = the paper's rule). 0.065 puts a thin side just under
# the finger roots (5-6 cm from H): the pinch, fingers over one side and the thumb on the other; free
# trials of the cracker box and the book from above held with the centre 6-7 cm toward the fingers.
FINGER_SHIFTS = (0.0, 0.04, 0.065)
PINCH_ALIGN = math.cos(math.radians(30.0))   # approach this close to a box's longest side: add the pinch
FACE_PINCH = 4                   # Candidate.face of the pinch across the approach face (see candidates)
ROLL_MAX_LENGTH = 0.30           # m, longest side up to which the hand may also roll by +-90 deg
# m: an object that is one box this thin across both short sides is a rod (a marker, a pen). Fingers
# across a rod lying down close under the palm above it and lift nothing; along it (the quarter
# roll) they hold it against the thumb, so its quarter rolls are tried first (the 18 mm marker: 0 of
# its first 6 candidates held, 6 of its quarter rolls' 7 did)
ROD_WIDTH = 0.03
# m: a pinch across a side this wide (the span along y_H) gets one more finger shift, the near edge
# THUMB_CLEAR past H, so the palm lies on the face, the thumb down the near side and the fingers down
# the far one. The fixed shifts miss it there: 0.04 leaves the thumb on the face (backed off, the
# fingers reach too little of the far side), 0.065 the fingers past it. The 85 mm wood block upright:
# 0 of 24 candidates held; palm-down with the block 50-60 mm toward the fingers, 43 of 48 poses did
WIDE_PINCH = (0.07, 0.10)
THUMB_CLEAR = 0.01


class GraspPoseError(ValueError):
    """Bad planner input (no boxes, a malformed approach vector, bad counts)."""


@dataclass(frozen=True)
class Candidate:
    """A grasp: ``pose`` of H in the object frame, the box it came from, a score in (0, 1] (higher first)."""

    pose: Pose
    box_index: int
    score: float
    x_t: float = 0.0
    alpha_t: float = 0.0
    mirrored: bool = False
    roll: float = 0.0            # rad about H's z from the paper's frame (0, pi, +-pi/2)
    finger_shift: float = 0.0    # m, box centre toward the fingers along y_H (0 = the paper's rule)
    standoff: float = 0.005      # m, H outside the face (the paper's 5 mm, more when backed off)
    face: int = 0                # 0 nominal, 1 mirrored, 2-3 the third axis's faces (support lost one),
    #                              4 the pinch across the approach face (x_H along the second side)
    lift: float = 0.0            # m along world up at rest, to clear the support (a short object's side)


def _unit(v, what) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-9:
        raise GraspPoseError(f'{what} must be a finite non-zero 3-vector, got {v.tolist()}')
    return v / np.linalg.norm(v)


def box_frames(box: mvbb.Box, centroid, approach, offset: float = 0.005) -> list[np.ndarray]:
    """The nominal and the mirrored T_O_H (4x4) of a box (Sect. 6.2 steps 1-3)."""
    approach = _unit(approach, 'approach')
    axes, ext = box.axes, box.extents
    lo = box.longest
    x = axes[:, lo]
    align = np.abs(axes.T @ approach)
    k = int(np.argmax(align))
    ref = approach
    if k == lo:
        # the fallback: the axis closest to the box-centre -> object-centroid direction
        v = np.asarray(centroid, dtype=float) - box.center
        others = [a for a in range(3) if a != lo]
        if np.linalg.norm(v) > 1e-6 and max(abs(axes[:, a] @ v) for a in others) > 1e-9:
            ref = v / np.linalg.norm(v)
        k = max(others, key=lambda a: (abs(axes[:, a] @ ref), -a))
    z = axes[:, k] * (1.0 if axes[:, k] @ ref >= 0 else -1.0)
    frames = []
    for zz in (z, -z):
        t = np.eye(4)
        t[:3, 0], t[:3, 1], t[:3, 2] = x, np.cross(zz, x), zz
        t[:3, 3] = box.center - (ext[k] / 2 + offset) * zz
        frames.append(t)
    return frames


def pinch_frame(box: mvbb.Box, approach, offset: float = 0.005):
    """(T_O_H, axis) of the pinch across the face the approach meets, or None when the approach is not
    within 30 deg of the box's longest side. There the paper's x_H (along the longest side) cannot lie
    across the approach and its frames are side faces only (a tall box from above had no top grasp):
    this frame has z_H along the approach onto the end face, x_H along the box's second side (axis, the
    one its variation runs along) and so the fingers across the thinnest side."""
    a = _unit(approach, 'approach')
    lo = box.longest
    c = float(box.axes[:, lo] @ a)
    if abs(c) < PINCH_ALIGN:
        return None
    z = box.axes[:, lo] * (1.0 if c >= 0 else -1.0)
    second = max((k for k in range(3) if k != lo), key=lambda k: (box.extents[k], -k))
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2] = box.axes[:, second], np.cross(z, box.axes[:, second]), z
    t[:3, 3] = box.center - (box.extents[lo] / 2 + offset) * z
    return t, second


def round_box_upright(box: mvbb.Box, points, approach, growth: float = 0.03) -> mvbb.Box:
    """A box whose cross-section about its longest axis is round (a lying cylinder, the marker) turned
    about that axis so that one short axis is along the approach: the MVBB of a round section has an
    arbitrary angle, and at 45 deg every face tilts the palm into the support (the large marker had
    no candidate). Kept as it is unless the re-fitted short sides grow by less than `growth` (a
    square prism such as the wood block keeps its true faces), the approach is along the axis, or the
    box is not elongated (longest side below ``1.5`` x the others: a ball's box has no axis)."""
    lo = box.longest
    if box.extents[lo] < 1.5 * max(box.extents[k] for k in range(3) if k != lo):
        return box
    axis = box.axes[:, lo]
    a = _unit(approach, 'approach')
    v = a - (a @ axis) * axis
    if np.linalg.norm(v) < 0.3:
        return box
    v /= np.linalg.norm(v)
    i, j = [k for k in range(3) if k != lo]
    axes = box.axes.copy()
    axes[:, i] = v if v @ box.axes[:, i] >= 0 else -v
    axes[:, j] = np.cross(axes[:, (j + 1) % 3], axes[:, (j + 2) % 3])     # keeps the frame right-handed
    pts = np.asarray(points, dtype=float)[box.indices] - box.center
    proj = pts @ axes
    lo_c, hi_c = proj.min(0), proj.max(0)
    ext = hi_c - lo_c
    if np.any(ext[[i, j]] > box.extents[[i, j]] * (1 + growth)) or len(pts) == 0:
        return box
    ext[lo] = box.extents[lo]
    centre = box.center + axes[:, [i, j]] @ (0.5 * (lo_c + hi_c)[[i, j]])
    return mvbb.Box(centre, axes, ext, box.indices, box.depth)


def _refit(box: mvbb.Box, points, axes: np.ndarray, growth: float) -> mvbb.Box | None:
    """The box's points bounded along ``axes`` (a right-handed frame), or None when a side grows by
    more than ``growth`` (the new axes do not bound the object as tightly as the box's own)."""
    pts = np.asarray(points, dtype=float)[box.indices] - box.center
    if len(pts) == 0:
        return None
    proj = pts @ axes
    lo_c, hi_c = proj.min(0), proj.max(0)
    ext = hi_c - lo_c
    if np.any(np.sort(ext) > np.sort(box.extents) * (1 + growth)):
        return None
    return mvbb.Box(box.center + axes @ (0.5 * (lo_c + hi_c)), axes, ext, box.indices, box.depth)


def round_box_level(box: mvbb.Box, points, approach, growth: float = 0.03,
                    squareness: float = 1.15) -> mvbb.Box:
    """A box round about every axis (a ball) turned so that one axis is along the approach: the MVBB of
    a sphere has an arbitrary orientation, and its tilted faces gave the 100 mm competition ball only
    approaches 34 deg off the vertical, none of which held. Kept as it is unless the box is nearly a
    cube (sides within ``squareness`` of each other) and the box refitted along the approach grows by
    less than ``growth`` (a true cube keeps its faces). The other two axes: the box's own first axis
    not along the approach, made square to it."""
    ext = np.asarray(box.extents, dtype=float)
    if ext.max() > squareness * ext.min():
        return box
    a = _unit(approach, 'approach')
    k = int(np.argmax(np.abs(box.axes.T @ a)))
    if abs(float(box.axes[:, k] @ a)) > 1.0 - 1e-9:
        return box
    u = next(box.axes[:, j] for j in range(3) if j != k)
    u = u - (u @ a) * a
    u /= np.linalg.norm(u)
    axes = np.column_stack([u, np.cross(a, u), a])
    level = _refit(box, points, axes, growth)
    if level is None:
        return box
    # x_H lies along the longest side (box_frames): the side along the approach, longer than the
    # others only by the cloud's sampling, is trimmed to just below them
    level.extents[2] = min(level.extents[2], level.extents[:2].max() * (1.0 - 1e-9))
    return level


def vary(T0: np.ndarray, box: mvbb.Box, x_t: float, alpha_t: float, axis: int | None = None) -> np.ndarray:
    """T0 translated by x_t along and rotated by alpha_t about a box axis through its centre: the one
    x_H was laid along (the longest, or the second for the pinch)."""
    a = box.axes[:, box.longest if axis is None else axis]
    c, s = math.cos(alpha_t), math.sin(alpha_t)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    r = np.eye(3) + s * k + (1 - c) * (k @ k)       # Rodrigues
    t = np.eye(4)
    t[:3, :3] = r @ T0[:3, :3]
    t[:3, 3] = box.center + r @ (T0[:3, 3] - box.center) + x_t * a
    return t


class PoseChecker:
    """Collision test of H poses in the object frame: the open hand against the object mesh."""

    def __init__(self, hand_model, mesh, q: dict | None = None):
        self.collider = HandCollider.from_model(hand_model, q)
        self.target = Target.from_mesh(mesh)
        self.T_grasp_base = np.linalg.inv(np.asarray(hand_model.T_base_grasp, dtype=float))
        self.checks = 0

    def free(self, T_O_H: np.ndarray) -> bool:
        self.checks += 1
        return not self.collider.collides(T_O_H @ self.T_grasp_base, self.target)


def free_range(checker: PoseChecker, T0, box: mvbb.Box, support=None, axis: int | None = None):
    """((x_lo, x_hi), (a_lo, a_hi)): the collision-free interval of x_t and of alpha_t around 0, scanned
    outward from the base pose in 1 mm and 1 deg steps (a free stretch beyond a collision, where the hand
    has slid off the box's end, is not part of the range). support: a SupportCheck the poses must pass;
    axis: the box axis of the variation (default the longest)."""
    axis = box.longest if axis is None else axis
    half = box.extents[axis] / 2

    def ok(T):
        return checker.free(T) and (support is None or support.ok(T))

    def reach(step, limit, make):
        last = 0.0
        for k in range(1, int(math.floor(limit / step + 1e-9)) + 1):
            if not ok(make(k * step)):
                break
            last = k * step
        return last

    xr = (-reach(X_STEP, half, lambda v: vary(T0, box, -v, 0.0, axis)),
          reach(X_STEP, half, lambda v: vary(T0, box, v, 0.0, axis)))
    ar = (-reach(ALPHA_STEP, ALPHA_MAX, lambda v: vary(T0, box, 0.0, -v, axis)),
          reach(ALPHA_STEP, ALPHA_MAX, lambda v: vary(T0, box, 0.0, v, axis)))
    return xr, ar


def _rot_z(T: np.ndarray, roll: float) -> np.ndarray:
    """T rolled by `roll` about its own z (the approach axis): the palm's rotation in its plane."""
    if roll == 0.0:
        return T
    c, s = math.cos(roll), math.sin(roll)
    r = np.eye(4)
    r[:2, :2] = [[c, -s], [s, c]]
    return T @ r


def _shift(T: np.ndarray, along_y: float = 0.0, back: float = 0.0) -> np.ndarray:
    """T moved by -along_y along its y (the object toward the fingers) and by -back along its z."""
    t = T.copy()
    t[:3, 3] -= along_y * T[:3, 1] + back * T[:3, 2]
    return t


class SupportCheck:
    """Does the open hand at an H pose (object frame) cut the support plane of the object at rest?

    The same test as the grasp trial's refusal (lowest point of the open hand's shapes below
    -tolerance in the world at the rest pose), on the box shapes' corners, vectorised."""

    def __init__(self, hand_model, rest: Pose, tolerance: float = 0.002):
        t_gb = np.linalg.inv(np.asarray(hand_model.T_base_grasp, dtype=float))
        pts = []
        for sh in hand_model.collision_geometry():
            t = t_gb @ sh.T_base_shape
            if sh.kind == 'box':
                c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * np.asarray(
                    sh.size) / 2
                pts.append(c @ t[:3, :3].T + t[:3, 3])
            else:   # sphere/capsule/cylinder: the end centres lowered by the radius (conservative below)
                half = sh.size[1] / 2 if len(sh.size) > 1 else 0.0
                ends = t[:3, 3] + np.outer([-1, 1], t[:3, 2] * half)
                pts.append(np.vstack([ends + [0, 0, sg * sh.size[0]] for sg in (-1, 1)]))
        self._pts = np.vstack(pts + [np.zeros((1, 3))])
        self._rest = rest.matrix()
        self._radius = max((sh.size[0] for sh in hand_model.collision_geometry() if sh.kind != 'box'),
                           default=0.0)
        self.tolerance = float(tolerance)

    def lowest(self, T_O_H: np.ndarray) -> float:
        t = self._rest @ T_O_H
        z = self._pts @ t[2, :3] + t[2, 3]
        return float(z.min()) - self._radius

    def ok(self, T_O_H: np.ndarray) -> bool:
        return self.lowest(T_O_H) >= -self.tolerance


def _score(rank: int, x_t: float, alpha_t: float, half: float, prior: float = 1.0) -> float:
    """Outer boxes first, then poses near the box's middle and nominal orientation, times the base's
    prior (the paper's nominal pose 1; the added rolls, shifts and faces below it, see candidates)."""
    return float(prior * math.exp(-(x_t / max(half, 1e-6)) ** 2 - (alpha_t / ALPHA_MAX) ** 2) / (1 + rank))


@dataclass(frozen=True)
class _Base:
    """A base pose of a box before the x_t / alpha_t variation."""

    T: np.ndarray
    mirrored: bool
    roll: float
    finger_shift: float
    standoff: float
    face: int
    prior: float
    ranges: tuple
    lift: float = 0.0
    axis: int | None = None      # the box axis of the x_t / alpha_t variation (None: the longest)


def _back_off(checker: PoseChecker, T: np.ndarray, max_back: float):
    """The smallest extra standoff (1 mm steps up to max_back) at which T's open hand is free, or None."""
    n = int(round(max_back / X_STEP))
    for k in range(n + 1):
        t = _shift(T, back=k * X_STEP)
        if checker.free(t):
            return k * X_STEP, t
    return None


def candidates(obj, hand_model, *, n_boxes: int = 5, samples_per_box: int = 40, seed: int = 0,
               offset: float = 0.005, approach=None, n_points: int = 3000, mvbb_options: dict | None = None,
               boxes: list | None = None, points=None, max_attempts_factor: int = 20,
               stats: dict | None = None, support: bool = True, max_standoff: float = MAX_STANDOFF,
               finger_shifts=FINGER_SHIFTS, rolls: bool = True,
               roll_max_length: float = ROLL_MAX_LENGTH) -> list[Candidate]:
    """Up to n_boxes x samples_per_box collision-free candidates for obj, best first.

    obj: an ObjectSpec (``mesh``, ``surface_points``, ``rest_pose``). approach: the hand's approach
    direction in the object frame; default world -z at the object's rest pose (from above).
    boxes/points: reuse a decomposition (then points are the cloud it was made from).
    stats (optional dict) receives draws, free draws and checks.

    The paper's rules give the nominal pose of each face (box_frames). Added, each documented on the
    Candidate: ``support`` drops poses whose open hand cuts the support plane at the rest pose (the
    trial's ``hand_in_ground``), and when a nominal face is lost that way (the mirrored pose of a top
    grasp comes from below) the third box axis's two faces are used instead; a pose whose open hand
    touches the object at ``offset`` (the thumb stands 15 mm proud of the palm) is backed off along -z
    in 1 mm steps up to ``max_standoff``; ``rolls``: the hand rolled by pi about its approach axis (x
    flipped: thumb on the other side) and, for boxes whose longest side is at most ``roll_max_length``,
    by +-pi/2 (the fingers along the long side instead of across it); ``finger_shifts``: H moved back
    along -y so the box centre sits that far toward the fingers (the SoftHand closes its fingers on
    objects at 4-5 cm from the palm centre); the pinch face (``pinch_frame``, face FACE_PINCH) when the
    approach is within 30 deg of the box's longest side, first within its kind. Every base pose is then
    varied by x_t and alpha_t (along and about x_H's box axis: the longest, the second for the pinch).
    """
    # one long function, on purpose: the rules above run in this order on one box's state (its frames,
    # the checker, the support, the rng); split, each piece would take most of that state as arguments
    if int(n_boxes) < 1 or int(samples_per_box) < 1:
        raise GraspPoseError('n_boxes and samples_per_box must be >= 1')
    if not (0.0 <= offset < 0.1):
        raise GraspPoseError(f'offset must be in [0, 0.1) m, got {offset!r}')
    if not (0.0 <= max_standoff <= 0.1):
        raise GraspPoseError(f'max_standoff must be in [0, 0.1] m, got {max_standoff!r}')
    shifts = tuple(float(v) for v in finger_shifts) or (0.0,)
    if not all(math.isfinite(v) and abs(v) < 0.15 for v in shifts):
        raise GraspPoseError(f'finger_shifts must be finite and below 0.15 m, got {finger_shifts!r}')
    if points is None:
        points = obj.surface_points(n_points, seed=seed)
    if boxes is None:
        boxes = mvbb.decompose(points, **(mvbb_options or {}))
    if not boxes:
        raise GraspPoseError('no boxes to plan on')
    rest = obj.rest_pose()
    up = rest.rotation().T @ np.array([0.0, 0.0, 1.0])          # world up in the object frame
    if approach is None:
        approach = rest.rotation().T @ np.array([0.0, 0.0, -1.0])
    centroid = np.asarray(points, dtype=float).mean(0)
    checker = PoseChecker(hand_model, obj.mesh)
    ground = SupportCheck(hand_model, rest) if support else None
    rng = np.random.default_rng(seed)
    out: list[Candidate] = []
    draws = free_draws = dropped_support = 0
    for rank, box in enumerate(boxes[:int(n_boxes)]):
        box = round_box_level(round_box_upright(box, points, approach), points, approach)
        nominal = box_frames(box, centroid, approach, offset)
        faces = [(m, bool(m), T0, None) for m, T0 in enumerate(nominal)]     # (face, mirrored, T, axis)
        pinch = pinch_frame(box, approach, offset)
        if (ground is not None and not all(ground.ok(T0) for _, _, T0, _ in faces)) or pinch is not None:
            # a nominal face under the support (e.g. the mirrored top grasp), or an approach along the
            # longest side, where the paper's pick between the other two axes (toward the centroid) is
            # arbitrary (the drill's grip faced sideways only): add the third axis's faces
            x = nominal[0][:3, 0]
            k = int(np.argmax(np.abs(box.axes.T @ nominal[0][:3, 2])))
            j = 3 - box.longest - k
            for face, sgn in ((2, 1.0), (3, -1.0)):
                z = sgn * box.axes[:, j]
                t = np.eye(4)
                t[:3, 0], t[:3, 1], t[:3, 2] = x, np.cross(z, x), z
                t[:3, 3] = box.center - (box.extents[j] / 2 + offset) * z
                faces.append((face, False, t, None))
        if pinch is not None:
            faces.append((FACE_PINCH, False) + pinch)
        roll_set = [0.0]
        if rolls:
            roll_set.append(math.pi)
            if box.extents[box.longest] <= roll_max_length:
                roll_set += [math.pi / 2, -math.pi / 2]
        bases: list[_Base] = []
        for face, mirrored, T_face, axis in faces:
            for roll in roll_set:
                rolled = _rot_z(T_face, roll)
                for shift in shifts + (_edge_shift(box, rolled) if face == FACE_PINCH else ()):
                    T = _shift(rolled, along_y=shift)
                    backed = _back_off(checker, T, max_standoff)
                    if backed is None:
                        continue
                    back, T = backed
                    if ground is not None and not ground.ok(T):
                        # lift the hand clear of the support (a side grasp of a short object), as long
                        # as H stays below the box's top and the lifted hand is still free
                        lifted = _lift_clear(ground, checker, T, box, up)
                        if lifted is None:
                            dropped_support += 1
                            continue
                        lift, T = lifted
                    else:
                        lift = 0.0
                    rngs = free_range(checker, T, box, ground, axis)
                    bases.append(_Base(T, mirrored, roll, shift, offset + back, face, 1.0, rngs, lift, axis))
        if not bases:
            continue
        bases = _interleave(bases, up, rod=len(boxes) == 1 and sorted(box.extents)[1] <= ROD_WIDTH)
        found: list[Candidate] = []
        for b in bases:                 # every base pose itself first (x_t = alpha_t = 0), best prior first
            if len(found) < samples_per_box:
                found.append(_candidate(b, b.T, rank, 0.0, 0.0, _half(box, b)))
        attempts = 0
        while len(found) < samples_per_box and attempts < max_attempts_factor * samples_per_box:
            attempts += 1
            b = bases[int(rng.integers(len(bases)))]
            (xr, ar) = b.ranges
            x_t, a_t = float(rng.uniform(*xr)), float(rng.uniform(*ar))
            draws += 1
            T = vary(b.T, box, x_t, a_t, b.axis)
            if checker.free(T) and (ground is None or ground.ok(T)):
                free_draws += 1
                found.append(_candidate(b, T, rank, x_t, a_t, _half(box, b)))
        out.extend(found)
    if stats is not None:
        stats.update(draws=draws, free_draws=free_draws, checks=checker.checks, boxes=len(boxes),
                     dropped_support=dropped_support)
    order = np.argsort([-c.score for c in out], kind='stable')
    return [out[i] for i in order]


def _edge_shift(box: mvbb.Box, T: np.ndarray) -> tuple:
    """(the finger shift of a WIDE_PINCH across the span along T's y_H,) or ()."""
    span = float(np.abs(box.axes.T @ T[:3, 1]) @ box.extents)
    if WIDE_PINCH[0] <= span <= WIDE_PINCH[1]:
        return (span / 2 + THUMB_CLEAR,)
    return ()


def _lift_clear(ground: SupportCheck, checker: PoseChecker, T: np.ndarray, box: mvbb.Box, up: np.ndarray):
    """(lift, T moved up by it along world z at rest) just enough for the open hand to clear the
    support, or None when that puts H above the box's top or into the object."""
    lift = ground.tolerance / 2 - ground.lowest(T)
    top = float(box.center @ up + 0.5 * np.abs(box.axes.T @ up) @ box.extents)
    t = T.copy()
    t[:3, 3] += lift * up
    if t[:3, 3] @ up > top or not ground.ok(t) or not checker.free(t):
        return None
    return float(lift), t


def _interleave(bases: list, up=None, rod: bool = False) -> list:
    """The base poses in a round-robin over their (roll, finger shift) kind, faces in order within a
    kind, so that the first few candidates of a box already differ in kind (a small trial budget tries
    several); prior = 1 for the first (the paper's nominal pose when it is usable), then 0.98, 0.96 ...
    (floored at 0.5).

    Kind order (up: world up in the object frame): the paper's roll 0 (unshifted, shifted), then a
    quarter roll whose fingers point up (away from the support, y_H . up > 0.5), then roll pi (both
    shifts), then the shifted up-roll, then the rest in the order made. The up-roll holds a large
    upright box from its side (the cracker box: palm on the 60 mm face, fingers along the height
    hooking the top, thumb round the vertical edge) and is tried within a budget of 6 trials. For a
    ``rod`` (see ROD_WIDTH) the quarter rolls come before all of these."""
    kinds: dict = {}
    for b in bases:
        kinds.setdefault((b.roll, b.finger_shift), []).append(b)
    made = list(kinds)

    def rank(kind):
        roll, shift = kind
        first = shift == min(k[1] for k in made)
        if roll == 0.0:
            r = 0 if first else 1
        elif roll == math.pi:
            r = 3 if first else 4
        elif up is not None and float(kinds[kind][0].T[:3, 1] @ up) > 0.5:
            r = 2 if first else 5
        else:
            r = 6
        if rod and abs(abs(roll) - math.pi / 2) < 1e-9:
            r -= 7
        return (r, made.index(kind))
    # within a kind the pinch first: where it exists (a tall box from above) it is the top grasp, the
    # paper's faces are then the box's sides; but within the up-roll the faces whose fingers do point
    # up: the pinch rolled a quarter shares the roll, yet it is a top grasp with the fingers level
    # (the bleach bottle's up-roll held from its side, its rolled pinch on the cap did not)
    def fingers_up(b):
        return up is not None and float(b.T[:3, 1] @ up) > 0.5

    def within(kind):
        upright = rank(kind)[0] in (2, 5)
        first = (lambda b: not fingers_up(b)) if upright else (lambda b: b.face != FACE_PINCH)
        return sorted(kinds[kind], key=lambda b: (first(b), b.face))
    queues = [within(k) for k in sorted(kinds, key=rank)]
    out = []
    while any(queues):
        for q in queues:
            if q:
                out.append(q.pop(0))
    return [_Base(b.T, b.mirrored, b.roll, b.finger_shift, b.standoff, b.face, max(0.5, 1.0 - 0.02 * i),
                  b.ranges, b.lift, b.axis) for i, b in enumerate(out)]


def _half(box: mvbb.Box, b: _Base) -> float:
    return float(box.extents[box.longest if b.axis is None else b.axis]) / 2


def _candidate(b: _Base, T: np.ndarray, rank: int, x_t: float, a_t: float, half: float) -> Candidate:
    return Candidate(Pose.from_matrix(T), rank, _score(rank, x_t, a_t, half, b.prior), x_t, a_t, b.mirrored,
                     b.roll, b.finger_shift, b.standoff, b.face, b.lift)
