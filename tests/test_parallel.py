"""Work shared out over forked processes (nodes/kernels/parallel.py): the results are
those of a serial loop whatever the children do, and no child outlives the call."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from animsynth.nodes.kernels import parallel
from animsynth.nodes.kernels.parallel import forked_map, threaded_blocks

pytestmark = pytest.mark.skipif(not parallel.can_fork(), reason="forked_map forks on Linux only")


def squares_and_pids(i: int) -> np.ndarray:
    """Item i's square, and which process computed it."""
    return np.array([i * i, os.getpid()], dtype=np.int64)


def assert_gone(pids: set[int]) -> None:
    """None of these processes exists any more (a zombie would still answer)."""
    for pid in pids - {os.getpid()}:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_children_and_parent_share_the_items_and_give_the_serial_results():
    parent = os.getpid()

    def slow_in_the_parent(i: int) -> np.ndarray:
        if os.getpid() == parent:
            time.sleep(0.2)  # the children's items are done before the parent takes them back
        return squares_and_pids(i)

    out = forked_map(slow_in_the_parent, 9, (2,), np.int64, workers=3)
    np.testing.assert_array_equal(out[:, 0], np.arange(9) ** 2)
    pids = set(out[:, 1].tolist())
    assert os.getpid() in pids and len(pids) > 1  # children drew some items
    assert_gone(pids)


def test_one_worker_or_one_item_computes_in_this_process():
    for count, workers in ((5, 1), (1, 4)):
        out = forked_map(squares_and_pids, count, (2,), np.int64, workers)
        np.testing.assert_array_equal(out[:, 0], np.arange(count) ** 2)
        assert set(out[:, 1].tolist()) == {os.getpid()}


def test_a_failing_child_leaves_its_items_to_the_parent():
    parent = os.getpid()

    def fails_in_children(i: int) -> np.ndarray:
        if os.getpid() != parent:
            raise RuntimeError("a child's error")
        return squares_and_pids(i)

    out = forked_map(fails_in_children, 6, (2,), np.int64, workers=2)
    np.testing.assert_array_equal(out[:, 0], np.arange(6) ** 2)
    assert set(out[:, 1].tolist()) == {parent}


@pytest.fixture
def forked(monkeypatch) -> list[int]:
    """The pids of the children forked while the test runs."""
    children = []
    fork = os.fork

    def recording_fork() -> int:
        pid = fork()
        if pid:
            children.append(pid)
        return pid

    monkeypatch.setattr(os, "fork", recording_fork)
    return children


def test_a_hung_child_neither_blocks_the_call_nor_outlives_it(forked):
    parent = os.getpid()

    def hangs_in_children(i: int) -> np.ndarray:
        if os.getpid() != parent:
            time.sleep(3600)  # as a child deadlocked on a lock held at fork time
        return squares_and_pids(i)

    start = time.monotonic()
    out = forked_map(hangs_in_children, 4, (2,), np.int64, workers=2)
    assert time.monotonic() - start < 60
    np.testing.assert_array_equal(out[:, 0], np.arange(4) ** 2)
    assert len(forked) == 1
    assert_gone(set(forked))


def test_an_error_of_the_work_is_raised_in_the_parent_and_children_are_reaped(forked):
    def fails_on_three(i: int) -> np.ndarray:
        if i == 3:
            raise ValueError("item 3 cannot be done")
        return squares_and_pids(i)

    with pytest.raises(ValueError, match="item 3"):
        forked_map(fails_on_three, 6, (2,), np.int64, workers=2)
    assert len(forked) == 1
    assert_gone(set(forked))


def test_when_no_process_can_be_forked_the_parent_does_all(monkeypatch):
    def no_fork() -> int:
        raise OSError("Resource temporarily unavailable")

    monkeypatch.setattr(os, "fork", no_fork)
    out = forked_map(squares_and_pids, 5, (2,), np.int64, workers=4)
    np.testing.assert_array_equal(out[:, 0], np.arange(5) ** 2)
    assert set(out[:, 1].tolist()) == {os.getpid()}


def test_threaded_blocks_cover_every_item_once_and_raise_a_block_s_error():
    written = np.zeros(103, dtype=np.int64)

    def count(block: slice) -> None:
        written[block] += 1

    threaded_blocks(count, 103, 10)
    np.testing.assert_array_equal(written, 1)

    def fail(block: slice) -> None:
        if block.start == 50:
            raise ValueError("block 50")

    with pytest.raises(ValueError, match="block 50"):
        threaded_blocks(fail, 103, 10)
