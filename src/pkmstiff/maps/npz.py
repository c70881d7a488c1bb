"""Uncompressed zip64 ``.npz`` files written in place and memory-mapped back.

:class:`_NpzWriter` builds a ``.npz`` exactly as :func:`numpy.savez` lays one out (uncompressed,
zip64), member by member or interleaved (a streamed map appends every chunk's rows to each result
array), under a temporary name renamed onto the target when complete; :func:`_map_npz` reads such a
file back with its large members memory-mapped. The format is generic; the messages say "map"
because maps are what pkmstiff streams.
"""

from __future__ import annotations

import io
import os
import secrets
import struct
import time
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..errors import PkmstiffError
from .blocks import _block_rows, _blocks, _rows, _rows_per_block

_ZIP64_LIMIT = 0xFFFFFFFF
_LOCAL_HEADER = struct.Struct("<IHHHHHIIIHH")           # zip local file header, 30 bytes
_CENTRAL_HEADER = struct.Struct("<IHHHHHHIIIHHHHHII")   # zip central directory header, 46 bytes
_ALIGN = 64                                             # member data offsets in a written .npz


def _npy_header(dtype, shape) -> bytes:
    """The ``.npy`` header (format 1.0 as :func:`numpy.save` writes it) of a C-order array."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": np.lib.format.dtype_to_descr(dtype),
                                               "fortran_order": False, "shape": tuple(shape)})
    return buf.getvalue()


def _pwrite(fd: int, data, offset: int) -> None:
    """Write all of ``data`` at ``offset`` of the file ``fd``."""
    view = memoryview(data).cast("B")
    while len(view):
        if hasattr(os, "pwrite"):
            n = os.pwrite(fd, view, offset)
        else:                                            # Windows
            os.lseek(fd, offset, os.SEEK_SET)
            n = os.write(fd, view)
        view, offset = view[n:], offset + n


class _Member:
    """One array of an :class:`_NpzWriter`: where it lies in the file, and ``state`` = (rows
    written, CRC-32 of the member so far), replaced as one tuple so that an interrupt never leaves
    the two inconsistent."""

    __slots__ = ("name", "dtype", "shape", "rows", "row_bytes", "size", "header_offset",
                 "data_offset", "state")

    def __init__(self, name, dtype, shape, header_offset, data_offset, header):
        self.name, self.dtype, self.shape = name, dtype, shape
        self.rows = shape[0] if shape else 1
        self.row_bytes = dtype.itemsize * (int(np.prod(shape[1:])) if len(shape) > 1 else 1)
        self.size = len(header) + self.rows * self.row_bytes
        self.header_offset, self.data_offset = header_offset, data_offset
        self.state = (0, zlib.crc32(header))


class _NpzWriter:
    """An uncompressed zip64 ``.npz``, as :func:`numpy.savez` writes it, built in place.

    Every member is laid out when it is reserved (its size follows from dtype and shape), so the
    members' data can be written in any interleaving, each in row order: a streamed map appends each
    chunk's rows to every result array. :meth:`close` writes the CRCs and the central directory.
    The file is built under a temporary name next to ``path`` (``.NAME.XXXX.part``) and renamed onto
    ``path`` by :meth:`close`, so ``path`` only ever holds a complete file (an existing one stays
    until then, and maps memory-mapped from it stay readable); :meth:`abort` removes it. Member data
    start on 64-byte boundaries of the file (a padding extra field in the local header), so arrays
    memory-mapped from it are aligned.
    """

    def __init__(self, path):
        self.path = Path(path)
        if self.path.is_dir():
            raise PkmstiffError(f"cannot write map {self.path}: it is a directory")
        if self.path.exists() and not os.access(self.path, os.W_OK):
            raise PkmstiffError(f"cannot write map {self.path}: permission denied")
        self.tmp = self.path.with_name(f".{self.path.name}.{secrets.token_hex(4)}.part")
        try:
            self.fd = os.open(self.tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL
                              | getattr(os, "O_BINARY", 0), 0o666)
        except OSError as exc:
            raise PkmstiffError(f"cannot write map {self.path}: {exc.strerror or exc}") from None
        self.members: dict[str, _Member] = {}
        self.end = 0
        t = time.localtime()
        self._dostime = (t.tm_hour << 11) | (t.tm_min << 5) | (t.tm_sec // 2)
        self._dosdate = ((t.tm_year - 1980) << 9) | (t.tm_mon << 5) | t.tm_mday

    def reserve(self, name: str, dtype, shape) -> _Member:
        """Lay out member ``name`` (``name.npy`` in the zip) of the given dtype and shape at the end
        of the file; writes its local header and ``.npy`` header."""
        dtype, shape = np.dtype(dtype), tuple(int(n) for n in shape)
        header = _npy_header(dtype, shape)
        fname = f"{name}.npy".encode("ascii")
        size = len(header) + (shape[0] if shape else 1) * dtype.itemsize * int(np.prod(shape[1:]))
        zip64 = struct.pack("<HHQQ", 0x0001, 16, size, size)
        before = self.end + _LOCAL_HEADER.size + len(fname) + len(zip64) + 4
        pad = (-before) % _ALIGN
        extra = zip64 + struct.pack("<HH", 0xA11E, pad) + b"\0" * pad   # alignment padding
        local = _LOCAL_HEADER.pack(0x04034B50, 45, 0, 0, self._dostime, self._dosdate, 0,
                                   _ZIP64_LIMIT, _ZIP64_LIMIT, len(fname), len(extra))
        data_start = self.end + len(local) + len(fname) + len(extra)
        _pwrite(self.fd, local + fname + extra + header, self.end)
        m = _Member(name, dtype, shape, self.end, data_start + len(header), header)
        self.members[name] = m
        self.end = data_start + m.size
        return m

    def append(self, m: _Member, block) -> None:
        """Write the next ``len(block)`` rows of member ``m`` (any array castable to its dtype with
        the member's row shape; a 0-d member takes its one value)."""
        rows, crc = m.state
        data = np.ascontiguousarray(block, dtype=m.dtype).reshape(-1)
        n = data.size * m.dtype.itemsize // m.row_bytes if m.row_bytes else 0
        if rows + n > m.rows:
            raise PkmstiffError(f"internal error: {m.name}: {rows + n} rows written of {m.rows}")
        buf = data.view(np.uint8)
        _pwrite(self.fd, buf, m.data_offset + rows * m.row_bytes)
        m.state = (rows + n, zlib.crc32(buf, crc))

    def fill(self, m: _Member, value) -> None:
        """Write ``value`` into the rows of member ``m`` not written yet."""
        todo = m.rows - m.state[0]
        if todo <= 0:
            return
        step = max(1, min(todo, _rows_per_block(m.row_bytes)))
        block = np.full((step,) + m.shape[1:], value, dtype=m.dtype)
        while todo > 0:
            k = min(step, todo)
            self.append(m, block[:k])
            todo -= k

    def add(self, name: str, a) -> _Member:
        """Reserve and write a whole array, block by block (read from its file if memory-mapped)."""
        a = np.asanyarray(a)
        m = self.reserve(name, a.dtype, a.shape)
        if a.ndim == 0:
            self.append(m, a)
        else:
            for s in _blocks(len(a), _block_rows(a)):
                self.append(m, _rows(a, s))
        return m

    def close(self) -> Path:
        """Write the CRCs and the central directory, and rename the file onto ``path``."""
        central = []
        for m in self.members.values():
            rows, crc = m.state
            if rows != m.rows:
                raise PkmstiffError(f"internal error: {m.name}: {rows} rows written of {m.rows}")
            _pwrite(self.fd, struct.pack("<I", crc), m.header_offset + 14)
            fname = f"{m.name}.npy".encode("ascii")
            extra = struct.pack("<HHQQQ", 0x0001, 24, m.size, m.size, m.header_offset)
            central.append(_CENTRAL_HEADER.pack(
                0x02014B50, (3 << 8) | 45, 45, 0, 0, self._dostime, self._dosdate, crc,
                _ZIP64_LIMIT, _ZIP64_LIMIT, len(fname), len(extra), 0, 0, 0, 0o600 << 16,
                _ZIP64_LIMIT) + fname + extra)
        directory = b"".join(central)
        n, at = len(central), self.end
        end64 = at + len(directory)
        tail = (struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, (3 << 8) | 45, 45, 0, 0, n, n,
                            len(directory), at)
                + struct.pack("<IIQI", 0x07064B50, 0, end64, 1)
                + struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, min(n, 0xFFFF), min(n, 0xFFFF),
                              min(len(directory), _ZIP64_LIMIT), min(at, _ZIP64_LIMIT), 0))
        _pwrite(self.fd, directory + tail, at)
        os.ftruncate(self.fd, end64 + len(tail))
        os.close(self.fd)
        self.fd = None
        os.replace(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Close and remove the temporary file (``path`` is left as it was)."""
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
        try:
            os.unlink(self.tmp)
        except FileNotFoundError:
            pass


_SMALL_MEMBERS = ("evaluated", "reachable", "singular", "rank", "loaded_converged", "stable",
                  "out_of_limits", "meta")


def _map_npz(path, skip=()) -> dict:
    """The arrays of an uncompressed ``.npz`` but those named in ``skip``: the masks, ``rank``,
    ``meta`` and a constant ``rotation`` (3,) read into memory, the others (points, per-point
    rotations, indices, vectors, matrices) memory-mapped read-only from the file."""
    path = Path(path)
    out = {}
    with zipfile.ZipFile(path) as zf, open(path, "rb") as fh:
        for info in zf.infolist():
            name = info.filename[:-4]
            if not info.filename.endswith(".npy") or name in skip:
                continue
            if info.compress_type != zipfile.ZIP_STORED:
                raise PkmstiffError(f"{path}: member {info.filename} is compressed; memory "
                                    "mapping needs an uncompressed .npz (as StiffnessMap.save and "
                                    "stiffness_map(out=...) write)")
            fh.seek(info.header_offset)
            fields = _LOCAL_HEADER.unpack(fh.read(_LOCAL_HEADER.size))
            fh.seek(info.header_offset + _LOCAL_HEADER.size + fields[-2] + fields[-1])
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            else:
                raise PkmstiffError(f"{path}: member {info.filename}: unsupported .npy format "
                                    f"{version}")
            if dtype.hasobject:
                raise PkmstiffError(f"{path}: member {info.filename} holds Python objects")
            if (name in _SMALL_MEMBERS or (name == "rotation" and len(shape) < 2) or 0 in shape
                    or not shape):
                with zf.open(info) as member:
                    out[name] = np.lib.format.read_array(member, allow_pickle=False)
            else:
                out[name] = np.memmap(path, dtype=dtype, mode="r", offset=fh.tell(), shape=shape,
                                      order="F" if fortran else "C")
    return out
