"""The candidates a database build simulates for an object: the planner's, in a fixed budget.

No rclpy. Its source is part of every row's code version (builder.code_version): a changed rule
stores other poses under the same candidate indices, so old rows must read as stale.
"""

from __future__ import annotations

import numpy as np

from softhand_sim.poses import Pose

# variations per box: above the paper's 40, since the added rolls, finger shifts and faces make up to 60
# base poses of one box, and the paper's x_t / alpha_t variations of them need room too; a one-box object
# (a book, a cereal box) gets its whole budget from that box
SAMPLES_PER_BOX = 300


def planner_candidates(obj, hand_model, max_candidates: int, seed: int) -> list:
    """The planner's candidates (softhand_planner.candidates.grasp_poses) as (pose, box index, score) triples.

    The paper's first 5 boxes x up to SAMPLES_PER_BOX variations (Sect. 6.3: 40), taken round-robin
    over the boxes so that a small max_candidates still spreads over every box (each box's list stays
    best first).
    Candidates whose open hand cuts the support plane at the object's rest pose are left out: the
    trial would reject them at t = 0 (``hand_in_ground``), and they would only use up the budget."""
    from softhand_planner.candidates import grasp_poses
    from softhand_planner.scene.hand_boxes import open_hand_free

    # the paper's 40 per box for a small budget (its best candidates are the same as before the added
    # faces), up to SAMPLES_PER_BOX for a large one
    per_box = min(SAMPLES_PER_BOX, max(40, int(max_candidates)))
    cands = grasp_poses.candidates(obj, hand_model, n_boxes=5, samples_per_box=per_box, seed=seed)
    if cands:
        plane = [((4.0, 4.0, 1.0), Pose((0.0, 0.0, -0.5)))]
        rest = obj.rest_pose().matrix()
        free = open_hand_free(hand_model, plane, np.array([rest @ c.pose.matrix() for c in cands]))
        cands = [c for c, ok in zip(cands, free) if ok]
    by_box = {}
    for c in cands:
        by_box.setdefault(c.box_index, []).append(c)
    out = []
    while len(out) < max_candidates and any(by_box.values()):
        for box in sorted(by_box):
            if by_box[box] and len(out) < max_candidates:
                c = by_box[box].pop(0)
                out.append((c.pose, c.box_index, c.score))
    return out
