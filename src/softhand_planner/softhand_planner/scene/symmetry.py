"""A ball's grasps at every turn about the vertical.

A sphere is the same sphere at any yaw, so a grasp its trials found to hold holds at every turn of its
grasp frame about the frame's z axis (up: ObjectSpec.grasp_frame gives a ball its rest orientation).
The database keeps the grasps of one yaw; the scene filter gets them at BALL_TURNS yaws and keeps those
the box leaves room for (a ball against a wall or the divider is grasped with the fingers along it).
Turned copies keep their candidate_index: they are the same trial's grasp. A ranked list of them tries
every candidate at its best turn before any candidate at its second (candidates_first): the scene's
rehearsals then look at different grasps, not one grasp at neighbouring yaws.
"""

from __future__ import annotations

import collections
import dataclasses
import math

from softhand_sim.poses import Pose

BALL_TURNS = 12   # 30 deg apart: the filter's rotation term then prefers the turn nearest the palm


def turned(grasps, turns: int = BALL_TURNS) -> list:
    """Every grasp (anything with a ``pose`` in the object frame) at ``turns`` yaws about the frame's
    z axis, the untouched ones first."""
    grasps = list(grasps)
    out = []
    for k in range(max(1, int(turns))):
        half = math.pi * k / turns
        turn = Pose((0.0, 0.0, 0.0), (0.0, 0.0, math.sin(half), math.cos(half)))
        out += [g if k == 0 else dataclasses.replace(g, pose=turn * g.pose) for g in grasps]
    return out


def symmetric_grasps(spec, grasps) -> list:
    """The grasps the scene filter should consider for the object ``spec`` (world.objects.ObjectSpec):
    a ball's at every turn, any other object's as stored."""
    return turned(grasps) if getattr(spec, 'is_ball', False) else list(grasps)


def candidates_first(kept: list, clear: int) -> tuple:
    """(kept, clear) as scene_filter.filter_neighbours_first returns them, reordered within the
    clear and the pushing groups: each candidate's first (best ranked) pose, in rank order, then each
    one's second, and so on."""
    def spread(grasps):
        turn = collections.Counter()   # poses of each candidate met so far
        order = []
        for k, g in enumerate(grasps):
            order.append((turn[g.candidate_index], k))
            turn[g.candidate_index] += 1
        return [grasps[k] for _, k in sorted(order)]
    return spread(kept[:clear]) + spread(kept[clear:]), clear
