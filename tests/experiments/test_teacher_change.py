"""The teacher-change experiment (dbnoil.experiments.teacher_change), on a tiny budget."""

from __future__ import annotations

import numpy as np

from dbnoil.experiments.teacher_change import joined, run_teacher_change, summarize


def test_a_tiny_teacher_change_runs_and_pairs_its_seeds() -> None:
    kw = dict(n_old=20, n_batches=2, batch_size=3, n_held_out=4, episodes=60, test_starts=4,
              timing_repeats=1)
    results = [run_teacher_change(s, **kw) for s in (0, 1)]
    for r in results:
        assert r.loglik_static.shape == r.loglik_updated.shape == r.loglik_refit.shape == (2,)
        assert np.all(r.loglik_static == r.loglik_static[0])  # the static expert never changes
        assert r.update_seconds > 0 and r.refit_seconds > 0
    s = summarize(results)
    assert s["n_seeds"] == 2 and s["gap_updated_to_refit"].shape == (2,)
    assert set(s["tests"]) >= {"loglik updated vs static", "sted updated vs static"}
    # the new behaviour is better explained once the expert has seen some of it
    assert all(r.loglik_updated[-1] > r.loglik_static[-1] for r in results)


def test_joined_keeps_every_trajectory_with_distinct_ids() -> None:
    import dbnoil

    a, b = dbnoil.simulate_demonstrations(2, seed=1), dbnoil.simulate_demonstrations(3, seed=2)
    both = joined([a, b])
    assert len(both) == 5 and len(set(both.ids)) == 5
    np.testing.assert_array_equal(both.positions[2], b.positions[0])
