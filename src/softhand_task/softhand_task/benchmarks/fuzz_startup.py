"""Start-up cases of the hostile-input suite: every node started with each parameter outside its spec.

For every parameter of interfaces_doc/*.yaml, the values its spec refuses (fuzz_bench's hostile parameter
values: a wrong type, one below and one above its range, NaN for a double) are given on the command
line, one start each (``-p name:=value``, as ``ros2 run`` passes them). The node must stop at once with
exit status 2 and one line that names the parameter: no traceback, and no run that goes on with the
value. A node still running after STARTUP_TIMEOUT has accepted it (it is stopped, and the case listed).
"""

from __future__ import annotations

import math
import subprocess
import time

STARTUP_TIMEOUT = 60.0   # s for a refused start to end: a hung or accepting start, not a duration


def ros_arg(value) -> str:
    """A value as the text of a ``-p name:=value`` argument (YAML, as rcl parses it)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        if math.isnan(value):
            return '.nan'
        if math.isinf(value):
            return '.inf' if value > 0 else '-.inf'
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(ros_arg(v) for v in value) + ']'
    return str(value)


def startup_values(p: dict) -> list:
    """(label, argument text) a start with parameter ``p`` must refuse (a read-only parameter may be
    set at start-up: its in-range values are not cases)."""
    from softhand_task.benchmarks.fuzz_bench import _hostile_parameter_values

    return [(label, ros_arg(v)) for label, v in _hostile_parameter_values(p) if 'read-only' not in label]


def start_refused(command: list, name: str, timeout: float = STARTUP_TIMEOUT) -> tuple:
    """Run a node's start command; (verdict, exit status, output): verdict 'refused' (status 2, the
    parameter named, no traceback), 'crash' (a traceback or another failing status), or 'accepted'
    (still running after timeout, or a clean exit)."""
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        return 'accepted', None, out.decode(errors='replace')
    text = out.decode(errors='replace')
    if 'Traceback' in text or proc.returncode not in (0, 2):
        return 'crash', proc.returncode, text
    if proc.returncode == 0:
        return 'accepted', 0, text
    return ('refused' if name in text else 'crash'), 2, text


def fuzz_startup(spec: dict, quick: bool = False) -> dict:
    """Every start-up case of one node's spec (quick: the first case of its first two parameters)."""
    from softhand_task.benchmarks.fuzz_bench import node_command

    t0 = time.monotonic()
    params = spec['parameters'][:2] if quick else spec['parameters']
    cases, crashes, accepted = 0, [], []
    for p in params:
        values = startup_values(p)
        for label, text in values[:1] if quick else values:
            cmd = node_command(spec, leave_out=p['name']) + ['-p', f'{p["name"]}:={text}']
            verdict, status, out = start_refused(cmd, p['name'])
            cases += 1
            case = f'{p["name"]} = {label} ({text})'
            if verdict == 'crash':
                tail = out.strip().splitlines()[-1:] or ['']
                crashes.append(f'{case}: exit {status}: {tail[0][:200]}')
            elif verdict == 'accepted':
                accepted.append(case)
    return {'node': spec['node'], 'startup_cases': cases, 'startup_crashes': crashes,
            'startup_accepted': accepted, 'startup_seconds': round(time.monotonic() - t0, 1)}
