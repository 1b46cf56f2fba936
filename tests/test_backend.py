"""The backend's thread helpers: a generator run one item ahead in a thread of its own
yields what it would have yielded, in order, raises where it would have raised, stops when
its caller stops, and gives its kernels the threads it was told."""

import threading

import numba
import pytest

from drinsgen.backend import one_ahead


def _counted(n, made, fail_at=None):
    """0 … n − 1, noting in ``made`` each item's thread as it is made."""
    for i in range(n):
        if i == fail_at:
            raise RuntimeError(f"item {i} failed")
        made.append((i, threading.get_ident(), numba.get_num_threads()))
        yield i


def test_the_items_come_in_order_made_in_another_thread_at_most_one_ahead():
    made, seen = [], []
    for item in one_ahead(_counted(50, made), threads=1):
        # the item the caller holds, one handed over and at most one being made
        assert len(made) <= item + 3
        seen.append(item)
    assert seen == list(range(50))
    assert {ident for _, ident, _ in made} != {threading.get_ident()}
    assert len({ident for _, ident, _ in made}) == 1


def test_the_generators_kernels_get_the_threads_asked_for():
    made = []
    list(one_ahead(_counted(3, made), threads=1))
    assert [k for _, _, k in made] == [1, 1, 1]
    if numba.config.NUMBA_NUM_THREADS >= 2:
        made = []
        list(one_ahead(_counted(3, made), threads=2))
        assert [k for _, _, k in made] == [2, 2, 2]


def test_a_failure_is_raised_in_the_caller_after_the_items_before_it():
    made, seen = [], []
    with pytest.raises(RuntimeError, match="item 4 failed"):
        for item in one_ahead(_counted(10, made, fail_at=4), threads=1):
            seen.append(item)
    assert seen == [0, 1, 2, 3]


def test_a_caller_that_stops_early_stops_and_joins_the_thread():
    made, closed = [], []

    def endless():
        try:
            i = 0
            while True:
                made.append(i)
                yield i
                i += 1
        finally:
            closed.append(threading.current_thread())

    items = one_ahead(endless(), threads=1, name="endless")
    assert [next(items) for _ in range(3)] == [0, 1, 2]
    with pytest.raises(ValueError, match="caller's"):
        items.throw(ValueError("the caller's failure"))
    # the thread has ended, and the generator was closed in it
    assert not any(t.name == "endless" for t in threading.enumerate())
    assert len(made) <= 5


def test_a_bad_thread_count_is_refused_before_the_thread_starts():
    with pytest.raises(ValueError, match="threads: 0; allowed: 1 or more"):
        next(one_ahead(iter([1]), threads=0))
