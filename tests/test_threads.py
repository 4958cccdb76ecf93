import os
import sys
import threading

import cv2
import pytest

from skintrack.threads import lower_priority, opencv_threads


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread nice values are Linux's")
def test_lower_priority_lowers_only_the_calling_thread():
    main_before = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    seen = {}

    def work():
        tid = threading.get_native_id()
        before = os.getpriority(os.PRIO_PROCESS, tid)
        seen["lowered"] = lower_priority(5)
        seen["change"] = os.getpriority(os.PRIO_PROCESS, tid) - before

        def child():  # a thread started by a lowered thread inherits its nice value
            seen["child"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

        t = threading.Thread(target=child)
        t.start()
        t.join()
        seen["own"] = os.getpriority(os.PRIO_PROCESS, tid)

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert seen["lowered"] and seen["change"] == min(5, 19 - main_before)
    assert seen["child"] == seen["own"]
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == main_before
    assert lower_priority(0) is False


def test_opencv_threads_are_restored():
    before = cv2.getNumThreads()
    with opencv_threads(1):
        assert cv2.getNumThreads() == 1
    assert cv2.getNumThreads() == before
    with pytest.raises(RuntimeError):
        with opencv_threads(1):
            raise RuntimeError("boom")
    assert cv2.getNumThreads() == before
