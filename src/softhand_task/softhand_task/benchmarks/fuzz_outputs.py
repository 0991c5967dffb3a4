"""What a fuzzed node says after each batch: its outputs finite, its rates held, its rejections counted.

``OutputWatch`` subscribes to every publisher of a node's interface spec (with the spec's QoS) and keeps
the newest message of each and how many came. After a batch of hostile messages on one subscription:

- every output topic that was publishing before the batches (``periodic``: at least two messages while
  the node settled) publishes again: the node kept its rates;
- the newest message of every output holds no NaN or infinity in any float field, nested messages and
  sequences included;
- for a subscription whose spec names ``rejections`` (a key of the node's /diagnostics status), that
  counter rose, and by no more than the messages sent: the rejected messages were counted.
"""

from __future__ import annotations

import math

import numpy as np

FLOAT_TYPES = ('double', 'float')
MAX_REPORTED = 3    # non-finite field paths named per message


def nonfinite_fields(msg, prefix: str = '') -> list:
    """Paths of the float fields of a ROS message (nested, in sequences) that are NaN or infinite."""
    bad = []
    for name, ftype in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        path = f'{prefix}{name}'
        base = ftype.split('[')[0]
        if base in FLOAT_TYPES:
            if not math.isfinite(value):
                bad.append(path)
        elif ftype.startswith('sequence<') or ftype.endswith(']'):
            inner = ftype[len('sequence<'):-1].split(',')[0] if ftype.startswith('sequence<') else base
            if inner in FLOAT_TYPES:
                arr = np.asarray(value, dtype=float)
                if arr.size and not np.isfinite(arr).all():
                    bad.append(f'{path}[{int(np.flatnonzero(~np.isfinite(arr))[0])}]')
            elif '/' in inner:
                for i, item in enumerate(value):
                    bad += nonfinite_fields(item, f'{path}[{i}].')
                    if len(bad) >= MAX_REPORTED:
                        break
        elif '/' in ftype:
            bad += nonfinite_fields(value, f'{path}.')
        if len(bad) >= MAX_REPORTED:
            break
    return bad[:MAX_REPORTED]


def _qos(entry: dict):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    q = entry.get('qos') or {}
    return QoSProfile(depth=int(q.get('depth', 10)),
                      reliability=ReliabilityPolicy.BEST_EFFORT if q.get('reliability') == 'best_effort'
                      else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if q.get('durability') == 'transient_local'
                      else DurabilityPolicy.VOLATILE)


class OutputWatch:
    """The newest message and the count of every output topic of one node, and the checks on them."""

    def __init__(self, probe, spec: dict, msg_class):
        self.node = spec['node']
        self.newest, self.counts, self.periodic, self.settle_total = {}, {}, set(), 0
        for pub in spec['publishers']:
            self.counts[pub['name']] = 0
            probe.create_subscription(msg_class(pub['type']), pub['name'],
                                      lambda m, t=pub['name']: self._take(t, m), _qos(pub))

    def _take(self, topic: str, msg) -> None:
        if topic == '/diagnostics' and not any(s.name.startswith(self.node) for s in msg.status):
            return        # another node's
        self.newest[topic] = msg
        self.counts[topic] += 1

    def settled(self) -> None:
        """The topics that publish on their own, as the node settled: each must go on doing so."""
        self.periodic = {t for t, n in self.counts.items() if n >= 2}
        self.settle_total = self.total(self.counts)

    def total(self, counts: dict) -> int:
        """Messages of the periodic topics in ``counts``: the node's own pace, to bound waits by."""
        return sum(counts[t] for t in self.periodic)

    def patience(self, times: int) -> int:
        """The periodic total at which a wait begun now gives up: once the node has published
        ``times`` what it published as it settled."""
        return self.total(self.counts) + times * max(1, self.settle_total)

    def marks(self) -> dict:
        return dict(self.counts)

    def published_since(self, marks: dict) -> bool:
        return all(self.counts[t] > marks[t] for t in self.periodic)

    def silent_since(self, marks: dict) -> list:
        return sorted(t for t in self.periodic if self.counts[t] <= marks[t])

    def nonfinite(self) -> list:
        """'topic: field' for every non-finite field of each topic's newest message."""
        return [f'{t}: {f}' for t, m in sorted(self.newest.items()) for f in nonfinite_fields(m)]

    def diagnostic(self, key: str) -> int | None:
        """The integer value of ``key`` in the node's newest /diagnostics status, or None."""
        msg = self.newest.get('/diagnostics')
        for st in (msg.status if msg is not None else ()):
            for kv in st.values:
                if kv.key == key:
                    try:
                        return int(kv.value)
                    except ValueError:
                        return None
        return None
