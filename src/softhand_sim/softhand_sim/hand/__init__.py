"""The hand model: hand descriptions generated from parameters in code (the SoftHand and a three-finger
gripper), their synergy block and the synergy maths (model, synergy).

``hand_urdf_path(name)`` writes the URDF of a named hand into ``cache_dir()`` (``$SOFTHAND_CACHE``, else
``$XDG_CACHE_HOME/softhand``, else ``~/.cache/softhand``; subfolder ``hands``) when it is missing or
stale (its text differs from what the current parameters generate) and returns the path.
``write_urdf(text, name)`` does the same for custom parameters, e.g.
``write_urdf(softhand.generate(SoftHandParams.original_2016()), 'softhand_2016')``.
"""

from __future__ import annotations

import os
import pathlib
import tempfile

from softhand_sim.hand import softhand, threefinger

HAND_NAMES = ('softhand', 'threefinger')
_GENERATORS = {'softhand': softhand.generate, 'threefinger': threefinger.generate}


def cache_dir() -> pathlib.Path:
    """<cache>/hands, <cache> = $SOFTHAND_CACHE, else $XDG_CACHE_HOME/softhand, else ~/.cache/softhand."""
    root = os.environ.get('SOFTHAND_CACHE')
    if not root:
        xdg = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
        root = os.path.join(xdg, 'softhand')
    return pathlib.Path(root) / 'hands'


def hand_urdf_text(name: str) -> str:
    """The URDF text of a named hand from the current parameters."""
    if name not in _GENERATORS:
        raise ValueError(f'unknown hand {name!r}; known hands: {", ".join(HAND_NAMES)}')
    return _GENERATORS[name]()


def write_urdf(text: str, name: str, directory: str | os.PathLike | None = None) -> pathlib.Path:
    """Write `text` to <directory>/<name>.urdf unless the file already holds exactly that text.

    The write is atomic (temporary file + rename), so concurrent processes never read a half file.
    """
    if not name or any(c in name for c in '/\\') or name.startswith('.'):
        raise ValueError(f'bad hand file name {name!r}')
    d = pathlib.Path(directory) if directory is not None else cache_dir()
    d.mkdir(parents=True, exist_ok=True)
    path = d / f'{name}.urdf'
    try:
        if path.read_text() == text:
            return path
    except (FileNotFoundError, UnicodeDecodeError):
        pass
    fd, tmp = tempfile.mkstemp(prefix=f'.{name}.', suffix='.urdf', dir=d)
    with os.fdopen(fd, 'w') as fh:
        fh.write(text)
    os.replace(tmp, path)
    return path


def hand_urdf_path(name: str) -> pathlib.Path:
    """Path of the named hand's URDF ('softhand' or 'threefinger'), regenerated if missing or stale."""
    return write_urdf(hand_urdf_text(name), name)
