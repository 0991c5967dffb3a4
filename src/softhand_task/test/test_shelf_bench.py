"""The shelf benchmark's figures from its runs (the runs themselves are the dry run's, tested with the
rehearsals and by the demo)."""

from softhand_task.benchmarks.shelf_bench import summarise


def _run(seed, placed, n, ranks, sim, kinds=('box',), points=5):
    objects = [{'object': f'{kinds[k % len(kinds)]}#{k}', 'result': 'placed' if k < placed else 'gave up'}
               for k in range(n)]
    return {'seed': seed, 'score': points * placed, 'placed': placed, 'objects': objects, 'wall_s': 10.0,
            'sim_s': 60.0, 'rehearsal_sim_s': sim, 'rehearsal_sim_played_s': sim + 5.0, 'rehearsals_run': 4,
            'choices': [{'object': f'o{k}', 'rank': r} for k, r in enumerate(ranks)]}


def test_placed_fraction_tuned_apart_median_rank_and_sim_per_placed():
    runs = [_run(1, 4, 5, [1, 2, None, 1], 40.0), _run(12, 3, 5, [3, 1, 4], 60.0)]
    out = summarise(runs, workers=2)
    assert out['placed'] == 7 and out['objects'] == 10 and out['placed_fraction'] == 0.7
    assert out['placed_fraction_tuned'] == 0.8 and out['placed_fraction_untuned'] == 0.6
    assert out['median_rank'] == 1.5                      # of 1, 2, 1, 3, 1, 4 (no grasp left out)
    assert out['rehearsal_sim_s_per_placed'] == round(100.0 / 7, 2)
    assert out['rehearsal_sim_played_s'] == 110.0 and out['workers'] == 2
    assert out['targets_met'] == {'placed_fraction': False, 'median_rank': True}
    assert [r['seed'] for r in out['per_seed']] == [1, 12]


def test_the_ball_task_is_judged_by_its_mean_score_and_reported_per_size():
    runs = [_run(1, 12, 20, [1], 40.0, ('ball_070', 'ball_120'), 1),
            _run(2, 9, 20, [2], 50.0, ('ball_070',), 1)]
    out = summarise(runs, workers=2, scene='balls')
    assert out['scene'] == 'balls' and out['mean_score'] == 10.5
    assert out['targets_met'] == {'mean_score': True}
    # seed 1: sizes in turn, balls 0-11 placed (six of each); seed 2: twenty ball_070, nine placed
    assert out['by_kind']['ball_120'] == {'count': 10, 'placed': 6, 'gave up': 4}
    assert out['by_kind']['ball_070'] == {'count': 30, 'placed': 15, 'gave up': 15}
