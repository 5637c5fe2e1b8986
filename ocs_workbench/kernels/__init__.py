"""Compiled (numba) kernels of the hot per-row loops; the numpy twins live in the tests only.

Every kernel is ``@njit(cache=True, nogil=True)``: compiled once per machine and cached, and it
releases the GIL so blocks can run in threads. numba checks a cached kernel against its own
source file only, not against the kernels of other files it calls and compiles in (``roll``
calls ``linsolve`` and ``pointload``, ``clean`` calls ``checks``): an edit of a called file
would leave the callers' cached code stale. So the cache directory is keyed on a hash of every
source file of this package (:func:`sources_hash`): any edit here starts a fresh cache. It sits
in ``__pycache__/numba/<hash>`` beside these sources (older hashes there are removed); where the
package directory is read-only (a system or wheel install) it goes to the user's cache
directory instead (``$XDG_CACHE_HOME/ocs_workbench/numba/<hash>``, default under ``~/.cache``).
An explicit ``NUMBA_CACHE_DIR`` always wins (and then keeping it fresh is the user's part).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def sources_hash() -> str:
    """16 hex digits of SHA-256 over the names and bytes of this package's ``*.py`` files."""
    h = hashlib.sha256()
    for path in sorted(HERE.glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _writable(path: Path) -> bool:
    """``path`` writable, or absent under a writable parent."""
    while not path.exists():
        path = path.parent
    return os.access(path, os.W_OK)


def cache_dir() -> str:
    """Where numba should cache the kernels (created): ``__pycache__/numba/<hash>`` beside the
    sources when that is writable (other hashes there removed), else the user cache's."""
    key = sources_hash()
    in_tree = HERE / "__pycache__" / "numba"
    if _writable(in_tree):
        path = in_tree / key
        if not path.exists() and in_tree.exists():
            for old in in_tree.iterdir():  # caches of earlier sources of this tree
                shutil.rmtree(old, ignore_errors=True)
        try:
            path.mkdir(parents=True, exist_ok=True)
            return str(path)
        except OSError:
            pass
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    path = root / "ocs_workbench" / "numba" / key
    path.mkdir(parents=True, exist_ok=True)
    return str(path)


def _set_cache_dir() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    where = cache_dir()
    os.environ["NUMBA_CACHE_DIR"] = where
    if "numba" in sys.modules:  # numba read its environment already: tell its config too
        sys.modules["numba"].config.CACHE_DIR = where


_set_cache_dir()
