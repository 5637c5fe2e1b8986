"""Estimation ahead of the consumer: windows estimated in order on a few threads.

The estimator spends its time in numpy, which releases the GIL, so while the main thread detects
and writes one block, the next ones are estimated beside it. Each window is estimated alone (the
only state shared is the tare of a fixed frame, taken from the first window before any work is
submitted), so the results do not depend on the number of threads.
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from ..config import Config
from ..errors import ModelError
from ..estimate.estimator import estimate_run, tare_ranges
from .types import EstimatedWindow, Window

__all__ = ["EstimationAhead", "default_threads"]

#: Fewer rows than this cannot be estimated (the filters need a few samples).
MIN_WINDOW_ROWS = 8


def default_threads() -> int:
    """Estimation threads per analysis: the CPUs this process may use, at most 2. The main thread
    reads, detects and writes beside them; on the 2-core benchmark machine two estimation
    threads kept both cores about 90 % busy, and a third gained nothing (hour run: 34–37 s
    against 30–35 s) for 100 MB more."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(2, n))


class EstimationAhead:
    """Estimates windows in order, up to ``threads`` of them ahead of the consumer.

    A context manager: leaving it normally waits for the pool; leaving it with an exception (an
    error, Ctrl-C, SIGTERM) cancels the windows not yet started and waits for the running ones.
    With ``threads=1`` no pool is made and each window is estimated when asked for.
    """

    def __init__(self, cfg: Config, model: Any, fs_hz: float, threads: int | None = None) -> None:
        self.cfg, self.model, self.fs_hz = cfg, model, fs_hz
        self.threads = default_threads() if threads is None else max(1, int(threads))
        self.seconds = 0.0  # estimation time of the windows delivered, summed over the threads
        self._tare: Any = None
        self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="ocsw-estimate") if self.threads > 1 else None

    def estimates(self, windows: Iterator[Window]) -> Iterator[EstimatedWindow]:
        """The windows' estimates, in the windows' order."""
        pending: deque[Future[EstimatedWindow]] = deque()
        for i, win in enumerate(windows):
            if i == 0 and self.cfg.sensors.frame_mode == "fixed":
                self._tare = tare_ranges(win.ext.time_s, win.ext.laser_range_m, self.cfg)
            if win.ext.n_samples < MIN_WINDOW_ROWS:
                raise ModelError(f"{win.ext.path}: a block of {win.ext.n_samples} rows is too short to estimate")
            if self._pool is None:
                yield self._delivered(self._estimate(win))
                continue
            pending.append(self._pool.submit(self._estimate, win))
            if len(pending) > self.threads:
                yield self._delivered(pending.popleft().result())
        while pending:
            yield self._delivered(pending.popleft().result())

    def _estimate(self, win: Window) -> EstimatedWindow:
        t0 = time.perf_counter()
        ext, cfg = win.ext, self.cfg
        est = estimate_run(ext.time_s, ext.laser_range_m, ext.frame_range_m, cfg, model=self.model, fs_hz=self.fs_hz,
                           tare_m=self._tare, row_offset=ext.row_offset)  # fmt: skip
        return EstimatedWindow(win, est, time.perf_counter() - t0)

    def _delivered(self, est: EstimatedWindow) -> EstimatedWindow:
        self.seconds += est.seconds
        return est

    def __enter__(self) -> EstimationAhead:
        return self

    def __exit__(self, exc_type: object, *_: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=exc_type is not None)
            self._pool = None
