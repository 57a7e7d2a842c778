"""The runner's sharing of work: task_groups splits items into one contiguous group per
local worker, and work mapped over those groups gives what one job gives."""
import numpy as np
import pytest

from monopose_cli.runner import map_tasks, task_groups


@pytest.mark.parametrize("n, jobs, groups", [(8, 2, 2), (9, 2, 2), (3, 4, 3), (1, 2, 1),
                                             (8, 1, 1), (5, 3, 3)])
def test_task_groups_cover_the_items_in_order_in_near_equal_groups(n, jobs, groups):
    g = task_groups(n, jobs)
    assert len(g) == groups
    assert [k for grp in g for k in grp] == list(range(n))       # all, once, in order
    sizes = [len(grp) for grp in g]
    assert max(sizes) - min(sizes) <= 1 and min(sizes) >= 1


def test_task_groups_of_nothing_is_empty():
    assert task_groups(0, 2) == []


class _Draws:
    """Each item's draws from its own seed, whichever task computes it."""

    def __call__(self, items):
        return [np.random.default_rng(k).normal(size=3) for k in items]


def test_work_over_groups_in_two_workers_equals_one_job():
    one = [r for res in map_tasks(_Draws(), [([k],) for k in range(7)], 1, False, "x")
           for r in res]
    two = [r for res in map_tasks(_Draws(), [(g,) for g in task_groups(7, 2)], 2, False, "x")
           for r in res]
    assert len(two) == 7
    assert all(np.array_equal(a, b) for a, b in zip(one, two))
