"""The machine-readable interface spec of interfaces_doc/ (one YAML file per node, see FORMAT.md).

Loads and validates the spec, compares it with what a running node shows in the ROS graph, and renders
the readable page interfaces_doc/README.md. Pure Python (PyYAML): the live data is gathered by the
caller (tests/test_interfaces.py) with rclpy's graph API.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

import yaml

# Endpoints every rclpy node has; they are implied by the spec, not listed.
IMPLICIT_PUBLISHERS = {'/rosout', '/parameter_events'}
IMPLICIT_SERVICE_SUFFIXES = ('/describe_parameters', '/get_parameter_types', '/get_parameters',
                             '/get_type_description', '/list_parameters', '/set_parameters',
                             '/set_parameters_atomically')
IMPLICIT_PARAMETERS = {'use_sim_time', 'start_type_description_service'}

ENDPOINT_KINDS = ('publishers', 'subscriptions', 'services')
_PARAM_TYPES = {'bool', 'integer', 'double', 'string', 'byte_array', 'bool_array', 'integer_array',
                'double_array', 'string_array'}
_QOS_VALUES = {'reliability': {'reliable', 'best_effort'}, 'durability': {'volatile', 'transient_local'}}


class SpecError(ValueError):
    """The spec file itself is malformed."""


@dataclass
class LiveNode:
    """What the graph shows of one node: names -> types, QoS by topic, parameters by name."""

    publishers: dict = field(default_factory=dict)      # name -> type
    subscriptions: dict = field(default_factory=dict)
    services: dict = field(default_factory=dict)
    qos: dict = field(default_factory=dict)             # ('publishers'|'subscriptions', name) -> dict
    parameters: dict = field(default_factory=dict)      # name -> {type, read_only, range, default}


def load_spec(directory) -> dict:
    """All node specs of a directory, by node name, validated."""
    specs = {}
    for path in sorted(pathlib.Path(directory).glob('*.yaml')):
        with open(path) as f:
            spec = yaml.safe_load(f)
        validate(spec, path.name)
        if spec['node'] in specs:
            raise SpecError(f'{path.name}: node {spec["node"]!r} is specified twice')
        spec['_file'] = path.name
        specs[spec['node']] = spec
    return specs


def validate(spec, where='spec') -> None:
    if not isinstance(spec, dict):
        raise SpecError(f'{where}: not a mapping')
    for key in ('node', 'package', 'executable', 'description'):
        if not isinstance(spec.get(key), str) or not spec[key]:
            raise SpecError(f'{where}: missing {key!r}')
    for kind in ENDPOINT_KINDS + ('parameters',):
        entries = spec.setdefault(kind, []) or []
        spec[kind] = entries
        if not isinstance(entries, list):
            raise SpecError(f'{where}: {kind} must be a list')
        names = set()
        for e in entries:
            if not isinstance(e, dict) or 'name' not in e or 'type' not in e or 'description' not in e:
                raise SpecError(f'{where}: every entry of {kind} needs name, type, description: {e!r}')
            if e['name'] in names:
                raise SpecError(f'{where}: {kind} lists {e["name"]!r} twice')
            names.add(e['name'])
            if kind == 'parameters':
                if e['type'] not in _PARAM_TYPES:
                    raise SpecError(f'{where}: parameter {e["name"]!r} has unknown type {e["type"]!r}')
            else:
                if not e['name'].startswith('/'):
                    raise SpecError(f'{where}: {kind} name {e["name"]!r} must be fully qualified')
                if e['type'].count('/') != 2:
                    raise SpecError(f'{where}: {e["name"]!r} type {e["type"]!r} is not pkg/msg/Type')
            if kind in ('publishers', 'subscriptions'):
                qos = e.get('qos')
                if not isinstance(qos, dict):
                    raise SpecError(f'{where}: {e["name"]!r} needs qos')
                for k, allowed in _QOS_VALUES.items():
                    if qos.get(k) not in allowed:
                        raise SpecError(f'{where}: {e["name"]!r} qos {k} must be one of {sorted(allowed)}')
            if kind == 'subscriptions' and 'rejections' in e:
                # counted in the node's own /diagnostics status, under this key
                if not isinstance(e['rejections'], str) or not any(
                        p['name'] == '/diagnostics' for p in spec.get('publishers') or ()):
                    raise SpecError(f'{where}: {e["name"]!r} rejections must name a key of the node\'s '
                                    '/diagnostics, and the node must publish /diagnostics')


def _rejections(entry: dict) -> str:
    key = entry.get('rejections')
    return f' Refused messages are counted in /diagnostics `{key}`.' if key else ''


def _is_implicit_service(name: str) -> bool:
    return name.endswith(IMPLICIT_SERVICE_SUFFIXES)


def compare(spec: dict, live: LiveNode) -> list:
    """Every difference between a node's spec and its live endpoints, in both directions."""
    diffs = []
    node = spec['node']
    for kind in ENDPOINT_KINDS:
        want = {e['name']: e['type'] for e in spec[kind]}
        have = dict(getattr(live, kind))
        if kind == 'publishers':
            have = {k: v for k, v in have.items() if k not in IMPLICIT_PUBLISHERS}
        if kind == 'services':
            have = {k: v for k, v in have.items() if not _is_implicit_service(k)}
        for name in sorted(set(want) - set(have)):
            diffs.append(f'{node}: {kind[:-1]} {name} is in the spec but not in the graph')
        for name in sorted(set(have) - set(want)):
            diffs.append(f'{node}: {kind[:-1]} {name} ({have[name]}) is in the graph but not in the spec')
        for name in sorted(set(want) & set(have)):
            if want[name] != have[name]:
                diffs.append(f'{node}: {kind[:-1]} {name} has type {have[name]}, spec says {want[name]}')
    for kind in ('publishers', 'subscriptions'):
        for e in spec[kind]:
            got = live.qos.get((kind, e['name']))
            if got is None:
                continue
            for k in ('reliability', 'durability'):
                if got.get(k) != e['qos'][k]:
                    diffs.append(f'{node}: {kind[:-1]} {e["name"]} has {k} {got.get(k)}, '
                                 f'spec says {e["qos"][k]}')
    want_p = {p['name']: p for p in spec['parameters']}
    have_p = {k: v for k, v in live.parameters.items() if k not in IMPLICIT_PARAMETERS}
    for name in sorted(set(want_p) - set(have_p)):
        diffs.append(f'{node}: parameter {name} is in the spec but not declared')
    for name in sorted(set(have_p) - set(want_p)):
        diffs.append(f'{node}: parameter {name} is declared but not in the spec')
    for name in sorted(set(want_p) & set(have_p)):
        w, h = want_p[name], have_p[name]
        if w['type'] != h['type']:
            diffs.append(f'{node}: parameter {name} has type {h["type"]}, spec says {w["type"]}')
        if bool(w.get('read_only', False)) != bool(h.get('read_only', False)):
            diffs.append(f'{node}: parameter {name} read_only is {h.get("read_only")}, spec says '
                         f'{w.get("read_only", False)}')
        if 'range' in w or h.get('range') is not None:
            wr = [float(x) for x in w['range']] if w.get('range') is not None else None
            hr = [float(x) for x in h['range']] if h.get('range') is not None else None
            if wr != hr:
                diffs.append(f'{node}: parameter {name} has range {hr}, spec says {wr}')
        if 'default' in w and not _same_value(w['default'], h.get('default')):
            diffs.append(f'{node}: parameter {name} defaults to {h.get("default")!r}, spec says '
                         f'{w["default"]!r}')
    return diffs


def _same_value(a, b) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b))
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b or a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return abs(float(a) - float(b)) <= 1e-9 * max(1.0, abs(float(a)))
    return a == b


def _cell(x) -> str:
    return str(x if x is not None else '').replace('|', '\\|').replace('\n', ' ')


def render_markdown(specs: dict) -> str:
    """The readable page, generated from the YAML files (README.md of interfaces_doc/)."""
    out = ['# softhand ROS interfaces', '',
           'Generated from the YAML files in this folder by `python tools/gen_interfaces_doc.py`; '
           'edit those, not this page. A system test (`tests/test_interfaces.py`) starts every node and '
           'fails on any difference between its live endpoints and its YAML file. The endpoints every '
           'rclpy node has (`/rosout`, `/parameter_events`, the parameter services, `use_sim_time`) are '
           'implied. QoS depth is documented but cannot be seen in the graph, so the test checks '
           'reliability and durability.', '']
    for name, s in specs.items():
        out += [f'## {name}', '', f'`{s["package"]}` / `{s["executable"]}` '
                f'(`./softhand run {s["package"]} {s["executable"]}`)', '', s['description'].strip(), '']
        for kind in ENDPOINT_KINDS:
            if not s[kind]:
                continue
            out.append(f'### {kind.capitalize()}')
            out.append('')
            if kind == 'services':
                out += ['| name | type | description |', '|---|---|---|']
                out += [f'| `{e["name"]}` | `{e["type"]}` | {_cell(e["description"])} |' for e in s[kind]]
            else:
                out += ['| name | type | QoS | rate | frame | units | description |',
                        '|---|---|---|---|---|---|---|']
                for e in s[kind]:
                    q = e['qos']
                    qos = f'{q["reliability"]}, {q["durability"]}, depth {q.get("depth", "")}'
                    out.append(f'| `{e["name"]}` | `{e["type"]}` | {qos} | {_cell(e.get("rate"))} | '
                               f'{_cell(e.get("frame"))} | {_cell(e.get("units"))} | '
                               f'{_cell(e["description"])}{_rejections(e)} |')
            out.append('')
        if s['parameters']:
            out += ['### Parameters', '',
                    '| name | type | default | range | read-only | units | description |',
                    '|---|---|---|---|---|---|---|']
            for p in s['parameters']:
                rng = p.get('range')
                out.append(f'| `{p["name"]}` | {p["type"]} | `{_cell(p.get("default"))}` | '
                           f'{_cell(rng) if rng is not None else ""} | '
                           f'{"yes" if p.get("read_only") else "no"} | {_cell(p.get("units"))} | '
                           f'{_cell(p["description"])} |')
            out.append('')
        for extra in ('notes',):
            if s.get(extra):
                out += [f'### {extra.capitalize()}', '', str(s[extra]).strip(), '']
    return '\n'.join(out).rstrip() + '\n'
