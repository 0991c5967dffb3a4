"""The pybullet World: a client id and the functions of physics.py and spawn.py as methods (the same
calls in the same order, so a run through the World repeats a run through the functions bit for bit)."""

from __future__ import annotations

from softhand_sim.engine import physics, spawn


class PybulletWorld:
    """A pybullet client as a World (engine/world.py). PybulletWorld(cid) wraps a client someone else
    owns; PybulletWorld.new() connects one that close() disconnects."""

    engine = 'pybullet'
    physics_dt = physics.PHYSICS_DT
    velocity_cap = physics.VELOCITY_CAP

    def __init__(self, cid: int, owned: bool = False, solver_iterations: int = physics.SOLVER_ITERATIONS):
        self.cid, self.owned, self.solver_iterations = int(cid), owned, int(solver_iterations)

    @classmethod
    def new(cls, gui: bool = False, solver_iterations: int = physics.SOLVER_ITERATIONS) -> PybulletWorld:
        return cls(physics.make_client(gui=gui, solver_iterations=solver_iterations), True, solver_iterations)

    # ---- stepping and state -------------------------------------------------------------------------
    def step(self) -> None:
        physics.step(self.cid)

    def reset(self, solver_iterations: int | None = None) -> None:
        if solver_iterations is not None:
            self.solver_iterations = int(solver_iterations)
        physics.reset_world(self.cid, self.solver_iterations)

    def set_solver_iterations(self, iterations: int) -> None:
        physics.set_solver_iterations(self.cid, iterations)

    def save_state(self) -> int:
        return physics.save_state(self.cid)

    def restore_state(self, state: int) -> None:
        physics.restore_state(self.cid, state)

    def remove_state(self, state: int) -> None:
        physics.remove_state(self.cid, state)

    def drop_stale_contacts(self) -> None:
        physics.drop_stale_contacts(self.cid)

    def close(self) -> None:
        if self.owned:
            physics.disconnect(self.cid)

    # ---- bodies -------------------------------------------------------------------------------------
    def load_plane(self, friction: float = 0.5) -> int:
        return physics.load_plane(self.cid, friction)

    def body_pose(self, body: int):
        return physics.body_pose(self.cid, body)

    def body_frame_pose(self, body: int):
        return physics.body_frame_pose(self.cid, body)

    def body_position(self, body: int) -> tuple:
        return physics.body_position(self.cid, body)

    def body_velocity(self, body: int) -> tuple:
        return physics.body_velocity(self.cid, body)

    def reset_body(self, body: int, pose) -> None:
        physics.reset_body(self.cid, body, pose)

    def reset_body_frame(self, body: int, pose) -> None:
        physics.reset_body_frame(self.cid, body, pose)

    def remove_body(self, body: int) -> None:
        physics.remove_body(self.cid, body)

    def contact_points(self, body_a: int, body_b: int | None = None) -> tuple:
        return physics.contact_points(self.cid, body_a, body_b)

    def min_distance(self, body_a: int, body_b: int, max_distance: float = 0.0) -> float:
        return physics.min_distance(self.cid, body_a, body_b, max_distance)

    def aabb(self, body: int) -> tuple:
        return physics.aabb(self.cid, body)

    # ---- spawning -----------------------------------------------------------------------------------
    def dynamic_body(self, **kwargs) -> int:
        return spawn.dynamic_body(self.cid, **kwargs)

    def static_box(self, half_extents, pose, friction: float, rgba) -> int:
        return spawn.static_box(self.cid, half_extents, pose, friction, rgba)

    def spawn_primitive(self, kind: str, size, mass: float, pose, friction: float = 0.8) -> int:
        return spawn.spawn_primitive(self.cid, kind, size, mass, pose, friction)

    def load_urdf_object(self, path: str, pose, mass=None, inertia=None, friction=None) -> int:
        return spawn.load_urdf_object(self.cid, path, pose, mass, inertia, friction)

    def hand_body(self, model, base_pose, friction=None, base_servo: str = 'force', **kwargs):
        return physics.HandBody(self.cid, model, base_pose, friction, base_servo, **kwargs)
