"""pybullet's friction rule in a MuJoCo world: a contact's coefficient is the product of its two geoms'
(Bullet's combined friction), where MuJoCo itself takes the larger of the two, or the coefficient of the
geom with the higher priority. The project's coefficients are pybullet's (finger 1.3, palm 1.6, objects
0.8, the trial plane 0.5), so under MuJoCo's own rule a finger held an object at 1.3 and an object slid
on the plane at 0.8, against 1.04 and 0.4 in pybullet.

Each geom is given a MuJoCo friction and priority so that MuJoCo's rule yields the product, for the
world's reference friction mu_ref, the one most of its free bodies share (a library object's 0.8, a
ball's 1.0):
- a static geom (plane, fixture): priority 2, mu_s mu_ref, which its contacts with the bodies take;
- a hand geom: priority 1, mu_h mu_ref, which its contacts with the bodies take;
- a body geom: priority 0, mu_o mu_ref: two bodies take the larger, the product when both have mu_ref.
The pairs this leaves wrong get explicit contact pairs with the product (MuJoCo's <pair> replaces the
dynamic contact of its two geoms): every hand geom with every static geom, and every geom of a body whose
friction is not mu_ref with the geoms of the hand, the statics and the other bodies.

No MuJoCo import: the world applies these settings to its MjSpec before each compile.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

STATIC, HAND, BODY = 'static', 'hand', 'body'
PRIORITY = {STATIC: 2, HAND: 1, BODY: 0}


@dataclass(frozen=True)
class FrictionGeom:
    """One geom as the rule sees it: its name, role (STATIC, HAND or BODY), owning body handle and
    pybullet friction coefficient."""

    name: str
    role: str
    owner: int
    mu: float


def reference_friction(geoms) -> float:
    """The friction most free bodies share (among equals, the first body's); 1.0 without bodies."""
    per_body = {}
    for g in geoms:
        if g.role == BODY:
            per_body.setdefault(g.owner, g.mu)
    if not per_body:
        return 1.0
    counts = Counter(per_body.values())
    best = max(counts.values())
    return next(mu for mu in per_body.values() if counts[mu] == best)


def geom_settings(geoms, mu_ref: float) -> list:
    """(name, MuJoCo friction, priority) per geom."""
    return [(g.name, g.mu * mu_ref, PRIORITY[g.role]) for g in geoms]


def explicit_pairs(geoms, mu_ref: float) -> list:
    """(name 1, name 2, mu) of the pairs the priorities get wrong, each once, in the geoms' order."""
    hand = [g for g in geoms if g.role == HAND]
    static = [g for g in geoms if g.role == STATIC]
    odd = [g for g in geoms if g.role == BODY and g.mu != mu_ref]
    out, seen = [], set()

    def add(a, b):
        key = (a.name, b.name) if a.name < b.name else (b.name, a.name)
        if key not in seen:
            seen.add(key)
            out.append((a.name, b.name, a.mu * b.mu))

    for h in hand:
        for s in static:
            add(h, s)
    for o in odd:
        for g in geoms:
            if g.owner != o.owner:
                add(o, g)
    return out
