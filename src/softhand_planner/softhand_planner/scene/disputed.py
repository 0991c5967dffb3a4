"""The planner's last ranking step: grasps another physics engine dropped come after the others.

A database may hold two engines' labels of the same candidates (database.grasp_db); a grasp that held
in the engine served but whose trial in the other engine did not is *disputed*: its label rests on one
engine alone. The scene filter ranks by quality and rotation; this keeps its order within the
undisputed and within the disputed grasps, and within each of its groups (clear of the neighbours
first, then those that press on one).
"""

from __future__ import annotations


def disputed_last(kept: list, clear: int, stored) -> tuple:
    """(ranked grasps, how many are clear of the neighbours): ``kept`` and ``clear`` as
    scene_filter.filter_neighbours_first returns them, ``stored`` the StoredGrasp records they came
    from."""
    disputed = {g.candidate_index for g in stored if getattr(g, 'disputed', False)}
    if not disputed:
        return kept, clear

    def partition(grasps):
        return ([g for g in grasps if g.candidate_index not in disputed]
                + [g for g in grasps if g.candidate_index in disputed])
    return partition(kept[:clear]) + partition(kept[clear:]), clear
