"""The read-ahead thread of the block pipeline (ocs_workbench.pipeline.ahead.ReadAhead): order,
errors raised in the consumer after the items before them, a bounded queue, a clean stop."""

from __future__ import annotations

import threading
import time

import pytest

from ocs_workbench.errors import InputDataError
from ocs_workbench.pipeline.ahead import ReadAhead, default_threads


def test_read_ahead_keeps_order_and_raises_the_readers_error_in_place():
    def items():
        yield from range(5)
        raise InputDataError("run.parquet: time_s decreases at row 7")

    got = []
    with pytest.raises(InputDataError, match="decreases"), ReadAhead(items(), depth=2) as read:
        for x in read:
            got.append(x)
    assert got == [0, 1, 2, 3, 4]


def test_read_ahead_is_bounded_and_stops_when_left_early():
    pulled = []
    closed = threading.Event()

    def items():
        try:
            for i in range(1000):
                pulled.append(i)
                yield i
        finally:
            closed.set()

    with ReadAhead(items(), depth=2) as read:
        it = iter(read)
        assert next(it) == 0
        time.sleep(0.3)
        assert len(pulled) <= 4  # one taken, two queued, one waiting to be queued
    assert closed.is_set() and len(pulled) < 10
    assert not [t for t in threading.enumerate() if t.name == "ocsw-read"]


def test_default_threads_are_the_cpus_this_process_may_use():
    import os

    assert default_threads() == len(os.sched_getaffinity(0))


class _Capture:
    """A block sink that keeps what it is given (and checks the thread it is called on)."""

    def __init__(self) -> None:
        self.peaks: set[float] = set()
        self.threads: set[str] = set()
        self.closed = False

    def add_block(self, block, context) -> None:
        assert block.alarm_peaks is not None
        self.peaks |= {t for t, _ in block.alarm_peaks}
        self.threads.add(threading.current_thread().name)

    def close(self, result) -> None:
        self.threads.add(threading.current_thread().name)
        self.closed = True

    def abort(self) -> None:
        pass


def test_sinks_get_the_blocks_alarm_peaks_on_one_thread_of_their_own(dirty_run, default_config):
    """Streamed on two threads, every block reaches the sinks with the peaks of its raw alarm runs
    (what the recording keeps full rate around), every final alarm's peak among them, and the
    sinks are called on one thread that is not the caller's."""
    from ocs_workbench.detect.kinds import ALARM_KINDS
    from ocs_workbench.pipeline import analyze

    sink = _Capture()
    result = analyze(dirty_run["run"], default_config, block_rows=dirty_run["block_rows"], sinks=[sink], threads=2)
    alarms = [ev for ev in result.events if ev.kind in ALARM_KINDS]
    assert alarms and all(ev.time_peak_s in sink.peaks for ev in alarms)
    assert sink.closed and len(sink.threads) == 1 and threading.current_thread().name not in sink.threads
