"""Thread priorities: background work (decoding, cues) yields the cores to the solver's thread.

The tracker's main thread sets the pace; decoding and cue extraction run beside it in threads (and
FFmpeg's and OpenCV's own). On a machine with few cores these compete with the solver for a core
whenever they run, and the scheduler shares a core equally among runnable threads. A background
thread calls `lower_priority` first: on Linux the nice value is per thread and inherited by the
threads it creates, so the decoder and worker threads started from it run at the lower priority too.
They still take every cycle the main thread leaves idle.

`in_background` runs one function beside a block; `one_ahead` computes an iterator's next item in a
background thread while the caller works on the current one (the tracker's prefetch of frame t+1).
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

log = logging.getLogger(__name__)

#: Nice value (0-19, higher yields more) of background threads relative to the process. Measured on
#: 2 cores with a thread decoding and extracting cues as fast as it can beside `solve_frame`: the
#: solve took 221 ms at the same priority, 135 ms at +10 and 105 ms alone.
BACKGROUND_NICE = 10


def lower_priority(increment: int | None = None) -> bool:
    """Raise the calling thread's nice value by `increment` (default `BACKGROUND_NICE`).

    Returns True where the priority was lowered; False where the platform has no per-thread nice
    value (not Linux) or refuses it. Lowering a priority needs no privileges, and it is not undone:
    call this in a thread that only does background work.
    """
    increment = BACKGROUND_NICE if increment is None else int(increment)
    if increment <= 0 or not hasattr(os, "setpriority") or not os.uname().sysname == "Linux":
        return False
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, min(os.getpriority(os.PRIO_PROCESS, tid) + increment, 19))
    except OSError as e:  # e.g. a sandbox without the call
        log.debug("thread priority not lowered: %s", e)
        return False
    return True


@contextmanager
def opencv_threads(n: int) -> Iterator[None]:
    """Run the block with OpenCV's own thread pool at `n` threads (process-wide), then restore it.

    The cue extractor already runs the cameras in threads of its own; OpenCV's parallel loops inside
    each call then only add CPU time (measured on 2 cores over 30 frames of 4 cameras' cues: 3.42 s of
    CPU with OpenCV's 2 threads, 2.91 s with 1, the same wall time).
    """
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(int(n))
    try:
        yield
    finally:
        cv2.setNumThreads(before)


_END = object()


@contextmanager
def in_background(function: Callable, *args, **kwargs):
    """Run `function(*args, **kwargs)` in a thread while the body of the `with` runs; yields its
    Future, done when the block ends. If the body fails, a result with a close() is closed."""
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="background", initializer=lower_priority)
    job = pool.submit(function, *args, **kwargs)
    try:
        yield job
    except BaseException:
        pool.shutdown(wait=True)
        if job.exception() is None and hasattr(job.result(), "close"):
            job.result().close()
        raise
    pool.shutdown(wait=True)


def one_ahead(iterator):
    """Yield the items of `iterator`, computing the next one in a background thread meanwhile.

    The tracker solves frame t while frame t+1 is decoded and its cues extracted (OpenCV and PyAV
    release the GIL), so the two share the cores instead of taking turns.
    """
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="prefetch", initializer=lower_priority) as pool:
        pending = pool.submit(next, iterator, _END)
        while True:
            item = pending.result()
            if item is _END:
                return
            pending = pool.submit(next, iterator, _END)
            yield item
