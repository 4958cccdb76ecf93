"""The suite's bounded fuzz run: 100 seeded mutations of every reader's real inputs (`benchmarks/fuzz.py`),
each case in a worker process with memory and time limits; every case must end read or refused with a
one-line InputError: no traceback, hang or crash."""

from __future__ import annotations

import pytest

from benchmarks import fuzz

CASES = 100


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz")
    return root, fuzz.write_seeds(root / "seeds")


@pytest.fixture(scope="module")
def worker():
    w = fuzz.Worker(memory_mb=3072)
    yield w
    w.close()


@pytest.mark.parametrize("target", list(fuzz.TARGETS))
def test_mutated_inputs_are_read_or_refused_in_one_line(target, seeds, worker, tmp_path):
    root, written = seeds
    summary = fuzz.fuzz(target, CASES, seed=7, out=tmp_path / "failures", timeout=30.0, seeds_root=root,
                        worker=worker, seeds=written)
    assert sum(summary.counts.values()) == CASES
    assert not summary.failures, f"{target}: {summary.counts}; " + "; ".join(
        f"{sig} (reproducer {where})" for sig, where in summary.failures.items())


def test_the_harness_sees_a_traceback_a_hang_and_a_crash(tmp_path):
    """The classification itself (so that the test above can fail): a case that raises, one that never
    returns and one that aborts its process are counted as what they are, and the worker is restarted."""
    w = fuzz.Worker(memory_mb=3072)
    try:
        kinds = {}
        for action in ("ok", "raise", "hang", "abort", "ok"):
            (tmp_path / "action.txt").write_text(action)
            kinds.setdefault(action, []).append(w.ask(fuzz.SELFTEST.name, tmp_path, timeout=10.0))
        assert [r["kind"] for r in kinds["ok"]] == ["ok", "ok"]
        assert kinds["raise"][0]["kind"] == "traceback" and "KeyError" in kinds["raise"][0]["signature"]
        assert kinds["hang"][0]["kind"] == "hang"
        assert kinds["abort"][0]["kind"] == "crash"
    finally:
        w.close()
