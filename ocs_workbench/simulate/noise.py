"""The lasers' Gaussian noise drawn one chunk ahead on a thread (for :mod:`.engine`).

numpy's ``Generator.standard_normal`` gives the same numbers however a row-major stream is cut
into calls (verified in tests/test_kernels_strip.py), and it releases the GIL while it fills an
array: the next chunk is drawn while the current block is computed, and the run's noise is the
same draws as one call per emitted block.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np


class NoiseStream:
    """Standard normals (float32), ``n_cols`` per row, for ``total_rows`` rows in order.

    Parameters
    ----------
    rng : numpy.random.Generator
        Used by this stream only (on its thread).
    n_cols, total_rows, chunk_rows : int
        Row width, the run's rows, and the rows drawn per call ahead of use.
    """

    def __init__(self, rng: np.random.Generator, n_cols: int, total_rows: int, chunk_rows: int) -> None:
        self._rng = rng
        self._cols = int(n_cols)
        self._left = int(total_rows)
        self._chunk = max(1, int(chunk_rows))
        self._buf = np.empty((0, self._cols), dtype=np.float32)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ocsw-sim-noise")
        self._next = self._submit()

    def _submit(self) -> Future[np.ndarray] | None:
        n = min(self._chunk, self._left)
        self._left -= n
        if n == 0:
            return None
        return self._pool.submit(self._rng.standard_normal, (n, self._cols), dtype=np.float32)

    def take(self, n: int) -> np.ndarray:
        """The next ``n`` rows, shape (n, n_cols), float32."""
        parts, have = [], 0
        while have < n:
            if len(self._buf) == 0:
                if self._next is None:
                    raise ValueError("NoiseStream: more rows asked than the run has")
                self._buf = self._next.result()
                self._next = self._submit()
            k = min(n - have, len(self._buf))
            parts.append(self._buf[:k])
            self._buf = self._buf[k:]
            have += k
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def close(self) -> None:
        self._pool.shutdown(wait=True)
