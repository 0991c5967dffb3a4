"""Root conftest: lets pytest run from the repository root without a colcon build."""

import pathlib
import sys

_ROOT = pathlib.Path(__file__).resolve().parent
for _pkg in ('softhand_sim', 'softhand_planner', 'softhand_task'):
    _path = str(_ROOT / 'src' / _pkg)
    if _path not in sys.path:
        sys.path.insert(0, _path)
