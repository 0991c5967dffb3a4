"""Contact sheet: a PNG grid of an object's best stored grasps, rendered from the simulation.

Each tile re-runs the stored trial (same seed, no shake) in a pybullet DIRECT world and renders the end
of the lift with getCameraImage and ER_TINY_RENDERER (no GPU, no display), so what is shown is what the
simulation did, not a drawing. No rclpy.
"""

from __future__ import annotations

import math
import pathlib

from softhand_planner.database.grasp_db import GraspDB, UnknownObjectError

TILE = 320   # px


def render_tiles(obj, hand: str, grasps, *, size: int = TILE, options: dict | None = None) -> list:
    """(image (H, W, 3) uint8, caption) per stored grasp of obj (an ObjectSpec or a library id),
    rendered after its re-simulated lift."""
    from softhand_sim.emulator.grasp_trial import GraspTrialWorld, TrialSettings
    from softhand_sim.engine import render
    from softhand_sim.hand.model import load_hand_model
    from softhand_sim.world.objects import get_object

    if isinstance(obj, str):
        obj = get_object(obj)
    model = load_hand_model(hand)
    tiles = []
    with GraspTrialWorld(model, settings=TrialSettings(**(options or {}))) as world:
        for g in grasps:
            res = world.run(obj, g.pose, seed=g.seed, shake=False)
            target = world.emulator.grasp_frame_pose().position
            img = render.orbit_image(world.cid, target, 0.35, 40.0, -25.0, size, size)
            verdict = 'held' if res.success else 'dropped'
            tiles.append((img, f'#{g.candidate_index} q={g.quality:.2f} {verdict}'))
    return tiles


def contact_sheet(db: GraspDB, object_id: str, hand: str, out, *, n: int = 6, size: int = TILE,
                  columns: int = 3, successful_only: bool = True) -> pathlib.Path:
    """Write a PNG of the n best successful grasps of object_id (a library id or a file's path;
    successful_only=False: the n best trials, failures included); returns its path. Raises
    UnknownObjectError for an object the database does not hold, and LookupError when it holds no
    successful grasp of it."""
    from PIL import Image, ImageDraw

    if n < 1:
        raise ValueError(f'n must be >= 1, got {n}')
    object_id, spec = db.resolve(object_id, hand)
    prov = db.current(object_id, hand)
    best = db.grasps(object_id, hand, limit=n, successful_only=successful_only)
    if not best:
        raise LookupError(f'the grasp database {db.path} holds no successful grasp of {object_id!r} '
                          f'for hand {hand!r}')
    seeds = {r['candidate_index']: r['seed'] for r in db.rows(object_id, hand)}
    config = db.current_config(object_id, hand)
    rows = [_WithSeed(g, seeds[g.candidate_index]) for g in best]
    tiles = render_tiles(spec or object_id, hand, rows, size=size, options=config.get('options') or {})
    cols = min(columns, len(tiles))
    nrows = math.ceil(len(tiles) / cols)
    sheet = Image.new('RGB', (cols * size, nrows * (size + 20) + 24), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    draw.text((6, 4), f'{object_id} / {hand}: best {len(tiles)} grasps (mesh {prov.mesh_hash[:10]})',
              fill=(0, 0, 0))
    for k, (img, caption) in enumerate(tiles):
        x, y = (k % cols) * size, 24 + (k // cols) * (size + 20)
        sheet.paste(Image.fromarray(img), (x, y))
        draw.text((x + 6, y + size + 3), caption, fill=(0, 0, 0))
    out = pathlib.Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out, format='PNG')
    return out


class _WithSeed:
    """A StoredGrasp with the seed of its trial."""

    def __init__(self, grasp, seed):
        self._g = grasp
        self.seed = int(seed)

    def __getattr__(self, name):
        return getattr(self._g, name)


__all__ = ['contact_sheet', 'render_tiles', 'UnknownObjectError']
