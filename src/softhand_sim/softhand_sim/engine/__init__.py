"""The physics engine boundary: the only room that imports pybullet (physics: client, stepping,
bodies, contacts, the hand body; spawn: objects and fixtures; render: camera pictures)."""

import contextlib
import os
import sys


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
