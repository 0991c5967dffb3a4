"""Two physics engines' labels of the same candidates side by side, from one grasp database.

A candidate is the same in both engines' builds when its index and pose digest are (the candidate code
does not depend on the engine); its label is whether its trial held. Agreement is the share of the
candidates both engines labelled on which the labels are equal; a disagreement is listed with both
trials' reasons. No rclpy, no physics.
"""

from __future__ import annotations

from softhand_planner.database.grasp_db import GraspDB


def compare_engines(db: GraspDB, hand_id: str = 'softhand', engines=('pybullet', 'mujoco'),
                    objects=None) -> dict:
    """Per object with current labels on both engines: candidates compared, labels agreeing, and
    the disagreements; the totals over them. ``objects`` None: every such object."""
    a, b = engines
    both = sorted(set(db.objects(hand_id, a)) & set(db.objects(hand_id, b)))
    if objects is not None:
        both = [o for o in both if o in set(objects)]
    per_object = []
    for obj in both:
        labels = [{(r['candidate_index'], r['pose_key']): r for r in db.rows(obj, hand_id, engine=e)}
                  for e in (a, b)]
        common = sorted(set(labels[0]) & set(labels[1]))
        differ = [k for k in common if labels[0][k]['success'] != labels[1][k]['success']]
        per_object.append({
            'object': obj, 'compared': len(common), 'agree': len(common) - len(differ),
            'agreement': round(1.0 - len(differ) / len(common), 3) if common else None,
            'disagreements': [{'candidate': k[0], a: bool(labels[0][k]['success']),
                               b: bool(labels[1][k]['success']), f'{a}_reason': labels[0][k]['reason'],
                               f'{b}_reason': labels[1][k]['reason']} for k in differ]})
    compared = sum(o['compared'] for o in per_object)
    agree = sum(o['agree'] for o in per_object)
    return {'engines': [a, b], 'hand': hand_id, 'objects': per_object, 'compared': compared,
            'agree': agree, 'agreement': round(agree / compared, 3) if compared else None,
            'only_one_engine': sorted(set(db.objects(hand_id, a)) ^ set(db.objects(hand_id, b)))}


def format_comparison(result: dict) -> str:
    """The comparison as a table, then its disagreements."""
    a, b = result['engines']
    lines = [f'{"object":24s} {"compared":>8s} {"agree":>6s} {"agreement":>9s}']
    for o in result['objects']:
        share = '-' if o['agreement'] is None else f'{100 * o["agreement"]:.0f} %'
        lines.append(f'{o["object"]:24s} {o["compared"]:8d} {o["agree"]:6d} {share:>9s}')
    total = '-' if result['agreement'] is None else f'{100 * result["agreement"]:.1f} %'
    lines.append(f'{"all":24s} {result["compared"]:8d} {result["agree"]:6d} {total:>9s}')
    if result['only_one_engine']:
        lines.append(f'labelled on one engine only: {", ".join(result["only_one_engine"])}')
    for o in result['objects']:
        for d in o['disagreements']:
            lines.append(f'  {o["object"]} candidate {d["candidate"]}: '
                         f'{a} {"held" if d[a] else "dropped"} ({d[f"{a}_reason"]}), '
                         f'{b} {"held" if d[b] else "dropped"} ({d[f"{b}_reason"]})')
    return '\n'.join(lines)
