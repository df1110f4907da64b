"""How the cores are shared out as torch threads between explorers and the learner."""

import pytest

from macarons_launch.plan import thread_counts


@pytest.mark.parametrize("cpus, workers, frozen, expected", [
    (2, 1, True, {"explorer": 2, "learner": 1}),     # frozen: the learner never trains
    (2, 2, True, {"explorer": 1, "learner": 1}),
    (2, 4, True, {"explorer": 1, "learner": 1}),     # never below one thread
    (2, 1, False, {"explorer": 1, "learner": 1}),    # a training learner needs its core
    (16, 3, False, {"explorer": 4, "learner": 4}),
    (8, 0, False, {"explorer": 8, "learner": 8}),    # task=replay: the learner alone
])
def test_no_more_threads_than_cores_when_automatic(cpus, workers, frozen, expected):
    counts = thread_counts(cpus, workers, frozen)
    assert counts == expected
    if not frozen and workers * counts["explorer"] < cpus:
        assert workers * counts["explorer"] + counts["learner"] <= cpus


def test_given_counts_are_kept():
    assert thread_counts(2, 2, False, explorer=3, learner=5) == {"explorer": 3, "learner": 5}
