"""One writer at a time for Numba's on-disk cache index.

Numba saves a cache entry by loading the function's index, taking the first
unused data-file name (``NAME.1.nbc``, ``.2`` ...), writing the index, then
the data (``numba.core.caching.IndexDataCacheFile.save``).  Two processes
that compile two signatures of one kernel at the same time (batch workers
sharing the cache, a test and its subprocess) both take ``.1``: the last
index and the last data file written can come from different processes, so
the index maps one signature to the other's machine code, and the next
process that loads it crashes (a segmentation fault in a cloth run, seen in
the development checkout).  Here each save holds an exclusive ``flock`` on
one lock file of the cache directory, reloads the index inside it, and writes
the data before the index, so an index never names a file that holds another
signature's code or is not written yet.  POSIX only (``fcntl``); elsewhere
Numba's own save runs.
"""

import importlib
import os
from types import ModuleType

fcntl: ModuleType | None
try:
    fcntl = importlib.import_module("fcntl")
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

from numba.core import caching

#: The lock file each cache directory gets (created there, never removed:
#: removing it while another process waits on it would let two writers in).
LOCK_NAME = "fastparticles-cache.lock"

_numba_save = caching.IndexDataCacheFile.save


def locked_save(self, key, data):
    """``IndexDataCacheFile.save`` under the directory's lock."""
    try:
        os.makedirs(self._cache_path, exist_ok=True)
        fd = os.open(os.path.join(self._cache_path, LOCK_NAME), os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:  # a cache directory we cannot create files in: Numba's own
        return _numba_save(self, key, data)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:  # a file system without flock (some NFS): Numba's own
            return _numba_save(self, key, data)
        overloads = self._load_index()
        name = overloads.get(key)
        if name is None:
            used = set(overloads.values())
            i = 1
            while self._data_name(i) in used:
                i += 1
            name = overloads[key] = self._data_name(i)
        self._save_data(name, data)  # data first: the index never names a missing file
        self._save_index(overloads)
    finally:
        os.close(fd)  # releases the lock


def install():
    """Put :func:`locked_save` in place of Numba's save (once; where the
    platform has ``flock`` and Numba has the methods it uses)."""
    cls = caching.IndexDataCacheFile
    needed = ("_load_index", "_save_index", "_save_data", "_data_name")
    if fcntl is None or cls.save is locked_save or not all(hasattr(cls, n) for n in needed):
        return
    cls.save = locked_save
