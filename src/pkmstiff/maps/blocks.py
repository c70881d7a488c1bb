"""Map arrays read block by block: (N, ...) arrays that may be memory-mapped from a file.

Statistics, masks, CSV export, saving and the streamed writer go through a map's arrays in blocks
of about :data:`_BLOCK_BYTES`, reading each block through :func:`_rows`, which drops the pages of a
file-backed array again after copying them, so that a map far larger than the memory can be
summarised and converted.
"""

from __future__ import annotations

import mmap

import numpy as np

#: bytes per block when map arrays are read or written piecewise (statistics, CSV, saving a
#: file-backed map, the fill of an interrupted streamed run): 8 MiB, so 2^20 float64 index values
_BLOCK_BYTES = 1 << 23


def _rows_per_block(row_bytes: int) -> int:
    """Rows of ``row_bytes`` bytes each in one block of about :data:`_BLOCK_BYTES` (at least 1)."""
    return max(1, _BLOCK_BYTES // max(1, row_bytes))


def _block_rows(a) -> int:
    """Rows of the (N, ...) array ``a`` in one block of about :data:`_BLOCK_BYTES`."""
    return _rows_per_block(a.dtype.itemsize * (int(np.prod(a.shape[1:])) if a.ndim > 1 else 1))


def _blocks(n: int, rows: int):
    """Consecutive slices of at most ``rows`` rows covering range(n)."""
    for start in range(0, n, rows):
        yield slice(start, min(n, start + rows))


def _file_backed(a) -> bool:
    """``a`` is a whole C-order array memory-mapped read-only from a file (not a view of one, nor a
    writable or copy-on-write mapping, whose pages must not be dropped)."""
    return (isinstance(a, np.memmap) and isinstance(a.base, mmap.mmap) and a.mode == "r"
            and a.flags.c_contiguous)


def _rows(a, s: slice):
    """``a[s]`` for a slice of rows, as a copy where ``a`` is memory-mapped from a file
    (:func:`load_map` with ``mmap=True``, a map streamed to disk): pages touched through a mapping
    stay resident in the process (and count in its RSS) while the mapping lives, so after copying
    the rows their pages (and the neighbours the kernel maps along on a fault) are released again
    (``madvise(MADV_DONTNEED)``: for a read-only file mapping, the data stay in the file and the
    page cache). Reading through the mapping, not the file's name, keeps this right when the file
    has been replaced since."""
    if not _file_backed(a) or a.ndim == 0 or not hasattr(mmap, "MADV_DONTNEED"):
        return a[s]
    view = a[s]
    out = np.array(view)
    mm = a.base
    base = np.frombuffer(mm, dtype=np.uint8, count=1).ctypes.data   # the mapping's address
    start = view.ctypes.data
    lo = max(base, start & ~0xFFFF)                      # whole 64 KiB fault-around windows
    hi = min(base + len(mm), (start + out.nbytes + 0xFFFF) & ~0xFFFF)
    if hi > lo:
        mm.madvise(mmap.MADV_DONTNEED, lo - base, hi - lo)
    return out
