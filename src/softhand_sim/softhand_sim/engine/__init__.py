"""The physics engine boundary: the only room that imports a physics engine.

Two engines stand behind one World protocol (world.py): 'pybullet' (the default; pybullet_engine.py
over physics.py: client, stepping, bodies, contacts, the hand body; spawn.py: objects and fixtures;
render.py: camera pictures) and 'mujoco' (mujoco_engine.py: the world, its states, body reads and
contacts; mujoco_spawn.py: the bodies spawned into it; mujoco_hand.py: the hand built from the same URDF
and synergy block). Only those modules import their engine.
``make_world(engine)`` builds an empty world; ``as_world(client)`` takes a World, or a pybullet client id
as older callers pass it.
"""

import contextlib
import os
import sys

ENGINES = ('pybullet', 'mujoco')
DEFAULT_ENGINE = 'pybullet'


@contextlib.contextmanager
def stdout_to_stderr():
    """Send the process's C-level stdout to stderr for a while (pybullet and V-HACD print there)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def check_engine(engine: str) -> str:
    """The engine name, or ValueError naming the known ones."""
    if engine not in ENGINES:
        raise ValueError(f'unknown physics engine {engine!r}; known engines: {", ".join(ENGINES)}')
    return engine


def make_world(engine: str = DEFAULT_ENGINE, **kwargs):
    """A new, empty World of the named engine (kwargs: gui, solver_iterations for pybullet; solver
    settings and sleep for mujoco), owning its client."""
    check_engine(engine)
    if engine == 'mujoco':
        from softhand_sim.engine.mujoco_engine import MujocoWorld
        return MujocoWorld(**kwargs)
    from softhand_sim.engine.pybullet_engine import PybulletWorld
    return PybulletWorld.new(**kwargs)


def as_world(client):
    """A World for ``client``: a World itself, or a pybullet client id (wrapped, not owned)."""
    if hasattr(client, 'engine'):
        return client
    from softhand_sim.engine.pybullet_engine import PybulletWorld
    return PybulletWorld(int(client))
