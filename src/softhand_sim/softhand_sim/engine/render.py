"""Pictures of a pybullet client from a camera (the tiny renderer: no display, no GPU)."""

from __future__ import annotations

import math

import numpy as np

from softhand_sim.engine import stdout_to_stderr

with stdout_to_stderr():
    import pybullet as pb


CAMERA_FOV = 60.0   # degrees, vertical: pybullet's computeProjectionMatrixFOV


def intrinsics(width: int, height: int, fov: float = CAMERA_FOV) -> tuple:
    """(fx, fy, cx, cy) in pixels of camera_image's pinhole: square pixels, the principal point at the
    image centre, fov the vertical field of view (degrees)."""
    fy = 0.5 * height / math.tan(math.radians(0.5 * fov))
    return fy, fy, 0.5 * width, 0.5 * height


def camera_image(cid: int, eye, look, width: int, height: int, fov: float = CAMERA_FOV,
                 near: float = 0.05, far: float = 5.0, up=(0, 0, 1)) -> np.ndarray:
    """An RGB image (height, width, 3) uint8 of the client seen from ``eye`` towards ``look``."""
    view = pb.computeViewMatrix(list(map(float, eye)), list(map(float, look)), list(up))
    proj = pb.computeProjectionMatrixFOV(fov, width / height, near, far)
    img = pb.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=cid)
    return np.asarray(img[2], dtype=np.uint8).reshape(height, width, 4)[:, :, :3]


def orbit_image(cid: int, target, distance: float, yaw: float, pitch: float, width: int, height: int,
                fov: float = 50.0, near: float = 0.02, far: float = 5.0) -> np.ndarray:
    """An RGB image (height, width, 3) uint8 from a camera ``distance`` m from ``target`` at ``yaw`` and
    ``pitch`` degrees (z up)."""
    view = pb.computeViewMatrixFromYawPitchRoll(list(map(float, target)), distance, yaw, pitch, 0.0, 2)
    proj = pb.computeProjectionMatrixFOV(fov, width / height, near, far)
    img = pb.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=cid)
    if img[2] is None or len(img[2]) == 0:
        raise RuntimeError('pybullet getCameraImage returned no image')
    return np.asarray(img[2], dtype=np.uint8).reshape(height, width, 4)[:, :, :3]


class PosableHand:
    """A hand URDF with a fixed base in a picture world: placed and shaped from recorded poses, never
    simulated."""

    def __init__(self, cid: int, urdf_path):
        self.cid = cid
        with stdout_to_stderr():
            self.body = pb.loadURDF(str(urdf_path), useFixedBase=True, physicsClientId=cid)
        self.joints = {pb.getJointInfo(self.body, j, physicsClientId=cid)[1].decode(): j
                       for j in range(pb.getNumJoints(self.body, physicsClientId=cid))}

    def pose(self, base_position, base_quaternion, joint_positions: dict) -> None:
        pb.resetBasePositionAndOrientation(self.body, list(base_position), list(base_quaternion),
                                           physicsClientId=self.cid)
        for name, q in joint_positions.items():
            if name in self.joints:
                pb.resetJointState(self.body, self.joints[name], float(q), physicsClientId=self.cid)
