"""Independent computations on several threads: same results, in order, errors passed on."""

import threading

import numpy as np
import pytest

from datr_tools.mask.concurrency import run_concurrently
from datr_tools.mask.refine import pixel_context


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_results_come_back_in_the_order_of_the_tasks(threads):
    names = []

    def task(value):
        def run():
            names.append(threading.current_thread().name)
            return value

        return run

    assert run_concurrently([task(k) for k in range(5)], threads=threads) == list(range(5))
    assert (names == [threading.current_thread().name] * 5) == (threads == 1)


def test_an_error_in_any_task_reaches_the_caller():
    def fail():
        raise ValueError("bad frame")

    for tasks in ([fail, lambda: 1], [lambda: 1, fail]):
        with pytest.raises(ValueError, match="bad frame"):
            run_concurrently(tasks, threads=2)


def test_pixel_context_is_the_same_on_one_or_two_threads():
    rng = np.random.default_rng(3)
    shape = (60, 40)
    candidate = rng.random(shape) < 0.6
    cleanup = candidate & (rng.random(shape) < 0.7)
    has_depth = candidate & (rng.random(shape) < 0.8)
    relative = np.where(has_depth, rng.normal(size=shape), 0).astype(np.float32)
    colour = rng.random(shape + (3,), dtype=np.float32)
    at = np.flatnonzero(candidate)
    one, two = (
        pixel_context(
            colour,
            candidate,
            cleanup,
            has_depth,
            relative,
            pixels_per_m=150.0,
            sensor_scale=0.5,
            at=at,
            threads=threads,
        )
        for threads in (1, 2)
    )
    assert np.array_equal(one, two)


@pytest.mark.parametrize("max_gap_px", [1.0, 6.5, 20.0])
def test_strips_of_the_gap_test_agree_with_the_whole_image(max_gap_px):
    import cv2

    from datr_tools.mask.cleanup import labels_within_gap

    rng = np.random.default_rng(5)
    rows, cols = np.mgrid[:300, :80]
    labels = 1 + (rows // 20) * 4 + cols // 20  # 60 blocks of 20 x 20 px, each a sparse label
    labels[rng.random(labels.shape) < 0.9] = 0  # background
    seeds = np.zeros(61, bool)
    seeds[[6, 31]] = True
    distance = cv2.distanceTransform((~seeds[labels]).astype(np.uint8), cv2.DIST_L2, 3)
    whole = np.bincount(labels[distance <= max_gap_px], minlength=61) > 0
    assert whole[seeds].all() and 3 < whole.sum() < 61  # the seeds, the background and some others
    for threads in (1, 2, 3):
        assert np.array_equal(labels_within_gap(labels, seeds, max_gap_px, threads=threads), whole)
