"""Independent computations of one frame on several CPU threads."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any


def run_concurrently(tasks: Sequence[Callable[[], Any]], *, threads: int) -> list:
    """The results of ``tasks`` (callables without arguments), in their order.

    numpy, OpenCV and torch release the interpreter lock in their array work, so tasks on
    separate threads run on separate cores: on the 2-core development machine two threads
    halve the wall time of two equal OpenCV tasks, which OpenCV's own parallel loops do not.
    Tasks must not write to the same array elements; the results are then the same for any
    ``threads``.

    Parameters
    ----------
    tasks : sequence of callables
        Started in this order, each on the first thread free.
    threads : int
        Worker threads; 1 or less runs the tasks one after the other on the caller's.
    """
    if threads <= 1 or len(tasks) < 2:
        return [task() for task in tasks]
    with ThreadPoolExecutor(max_workers=min(threads, len(tasks))) as pool:
        futures = [pool.submit(task) for task in tasks]
        return [future.result() for future in futures]
