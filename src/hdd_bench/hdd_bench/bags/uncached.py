"""A file written past the page cache (``O_DIRECT``), for the bags, and a bag's chunks read so.

A bag is written once, front to back, at 17.5 MB per simulated second, and read later if at
all.  Buffered, every byte is first copied into page-cache pages the kernel must find for it:
on a virtual machine whose host takes freed guest memory back (virtio-balloon free page
reporting), each of those pages is a fault on the host, and writing a bag ran at a fraction
of the disk's rate.  Written with ``O_DIRECT`` from one staging buffer that
is reused (so its memory stays mapped), the bytes go from that buffer to the device.

``O_DIRECT`` wants the buffer, the file offset and the length aligned to the device's block:
the file is staged in :data:`STAGE` bytes and written in whole pages, on a thread while the
next stage fills; :meth:`UncachedFile.flush` writes the last partial page's few bytes through
an ordinary descriptor, so once a flush has landed the file is exactly what was written (the
recorder flushes after every chunk: a killed bench leaves whole chunks, and at most the last
one cut short, which the readers and ``hdd-bench recover`` skip).  The kernel keeps the two
descriptors coherent (a direct write of a page first writes back and drops its cached copy).  Where the filesystem
refuses ``O_DIRECT`` (some network and FUSE filesystems, other systems than Linux),
:func:`reopen_uncached` keeps the ordinary buffered file.
"""
from __future__ import annotations

import errno
import mmap
import os
import queue
import threading

import numpy as np

ALIGN = 4096                 # bytes: a page, a multiple of every device's logical block size
STAGE = 4 << 20              # bytes staged before a write: 4 MiB
BUFFERS = 3                  # staging buffers: one filling, up to two written behind


class UncachedFile:
    """Append-only binary file written with ``O_DIRECT`` from a staging buffer; the file-object
    calls the MCAP writer makes (``write``, ``tell``, ``flush``, ``close``) and the disk-full
    path's rewind (``seek`` back, ``truncate``)."""

    def __init__(self, fd: int, name: str, written: bytes = b""):
        self.fd, self.name = fd, name
        self._tail_fd = os.open(name, os.O_WRONLY)        # the partial last page, buffered
        # staging buffers, page aligned as O_DIRECT needs: the full ones are written in order by
        # a thread of this file's own while the next one fills, so the device is kept busy
        self._bufs = [_take_buffer() for _ in range(BUFFERS)]
        self._free: queue.Queue = queue.Queue()
        for buf in self._bufs:
            self._free.put(memoryview(buf))
        self._view = self._free.get()
        self._base = 0                         # file offset of the staging buffer's first byte
        self._fill = 0                         # bytes staged
        self._writes: queue.Queue = queue.Queue()        # (buffer, file offset, bytes) to write, in order
        self._error: OSError | None = None                # what a write behind raised
        self._writer = threading.Thread(target=self._write_pages_behind, name="uncached-write", daemon=True)
        self._writer.start()
        self.closed = False
        self.write(written)

    def write(self, data) -> int:
        src = memoryview(data).cast("B")
        i = 0
        while i < len(src):
            k = min(STAGE - self._fill, len(src) - i)
            self._view[self._fill:self._fill + k] = src[i:i + k]
            self._fill += k
            i += k
            if self._fill == STAGE:
                self._write_behind(STAGE)
        return len(src)

    def fileno(self) -> int:
        return self.fd

    def tell(self) -> int:
        return self._base + self._fill

    def flush(self) -> None:
        """Hand every byte written so far to the file: the whole pages are written behind, and
        the last partial page's bytes through an ordinary descriptor (so the file always ends
        where the data does, with no padding to cut off); :meth:`drain` waits for the pages."""
        self._raise_error()
        if self.closed or not self._fill:
            return
        whole = self._fill // ALIGN * ALIGN
        if whole:
            self._write_behind(whole)
        if self._fill:
            tail = self._view[:self._fill]
            if os.pwrite(self._tail_fd, tail, self._base) != len(tail):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), self.name)

    def drain(self) -> None:
        """Until every byte flushed is in the file (and the file exactly as long as written)."""
        self._wait()

    def seek(self, pos: int, whence: int = 0) -> int:
        """Back to ``pos`` (bytes from the start, at most :meth:`tell`): what was written after
        it is dropped from the staging buffer; :meth:`truncate` then cuts the file there."""
        if whence != 0 or not 0 <= pos <= self.tell():
            raise OSError(errno.EINVAL, f"{self.name}: an uncached file only seeks back, to 0..{self.tell()}")
        self._wait(raise_error=False)          # a write that failed behind is what this rewinds
        if pos < self._base:
            self._base = pos // ALIGN * ALIGN
            got = os.preadv(self.fd, [self._view[:ALIGN]], self._base)
            if got < pos - self._base:
                raise OSError(errno.EIO, f"{self.name}: could not read back the page at {self._base}")
        self._fill = pos - self._base
        return pos

    def truncate(self, size: int | None = None) -> int:
        """Cut the file at ``size`` (default: :meth:`tell`), what is staged written first."""
        self.flush()
        self._wait()
        size = self.tell() if size is None else size
        os.ftruncate(self.fd, size)
        return size

    def close(self) -> None:
        if self.closed:
            return
        try:
            self.flush()
            self._wait()                       # a last page the disk refused is an error, not a silent end
        finally:
            self._wait(raise_error=False)
            self._writes.put(None)
            self._writer.join()
            self.closed = True
            os.close(self.fd)
            os.close(self._tail_fd)
            self._view.release()
            while not self._free.empty():
                self._free.get().release()
            for buf in self._bufs:
                _give_back(buf)

    def _write_behind(self, length: int) -> None:
        """Hand the first ``length`` bytes staged (whole pages) to the writing thread, and stage
        on in a free buffer, starting with the bytes after them."""
        self._raise_error()
        view, at, fill = self._view, self._base, self._fill
        other = self._free.get()               # waits while every other buffer is being written
        other[:fill - length] = view[length:fill]
        self._writes.put((view, at, length))
        self._view, self._base, self._fill = other, at + length, fill - length

    def _write_pages_behind(self) -> None:
        while (job := self._writes.get()) is not None:
            view, at, length = job
            try:
                if self._error is None:        # after a failed write the rest is dropped (rewound)
                    _pwrite_pages(self.fd, view[:length], at, self.name)
            except OSError as exc:
                self._error = exc
            finally:
                self._free.put(view)
                self._writes.task_done()
        self._writes.task_done()

    def _wait(self, raise_error: bool = True) -> None:
        """Until every write handed over is done; raise what one raised."""
        self._writes.join()
        if raise_error:
            self._raise_error()
        else:
            self._error = None

    def _raise_error(self) -> None:
        err, self._error = self._error, None
        if err is not None:
            raise err


# Staging buffers kept from one file to the next in a process (a population worker writes a bag
# per run): a new mapping's pages are new memory, a host fault each on a VM whose host takes the
# guest's free memory back, and three of them are 12 MB per bag.
_POOL: list = []
_POOL_LOCK = threading.Lock()
_POOL_MAX = 2 * BUFFERS


def _take_buffer():
    with _POOL_LOCK:
        if _POOL:
            return _POOL.pop()
    return mmap.mmap(-1, STAGE)


def _give_back(buf) -> None:
    with _POOL_LOCK:
        if len(_POOL) < _POOL_MAX:
            _POOL.append(buf)
            return
    buf.close()


def _pwrite_pages(fd: int, view: memoryview, at: int, name: str) -> None:
    done = 0
    while done < len(view):
        n = os.pwrite(fd, view[done:], at + done)
        if n <= 0 or n % ALIGN:
            # a short write is the disk filling; the rest cannot follow at an unaligned offset
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), name)
        done += n


def reopen_uncached(fh):
    """The buffered file ``fh`` (opened for writing, with a few bytes written) as an
    :class:`UncachedFile` at the same position, or ``fh`` itself where ``O_DIRECT`` is refused."""
    flag = getattr(os, "O_DIRECT", None)
    if flag is None:
        return fh
    fh.flush()
    try:
        fd = os.open(fh.name, os.O_RDWR | flag)
    except OSError as exc:
        if exc.errno in (errno.EINVAL, errno.EOPNOTSUPP, errno.ENOTSUP):
            return fh
        raise
    try:
        with open(fh.name, "rb") as rd:
            written = rd.read()
        uncached = UncachedFile(fd, fh.name, written)
        uncached.flush()                      # the first page, once, to see the device accepts it
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EINVAL, errno.EOPNOTSUPP, errno.ENOTSUP):
            return fh
        raise
    fh.close()
    return uncached


class AlignedBuffer:
    """A page-aligned byte buffer reused from read to read (grown when a read needs more)."""

    def __init__(self):
        self.array = np.empty(0, dtype=np.uint8)

    def at_least(self, n: int) -> np.ndarray:
        if self.array.size < n:
            self.array = np.frombuffer(mmap.mmap(-1, -(-n // STAGE) * STAGE), dtype=np.uint8)
        return self.array


def open_uncached_read(path) -> int | None:
    """A descriptor of ``path`` for :func:`pread_uncached`, or None where ``O_DIRECT`` is refused.

    A bag read once for its analysis, like a bag written, would otherwise fill fresh page-cache
    pages: on this kind of VM a host fault each (a 60 s bag: 1 GB of them)."""
    flag = getattr(os, "O_DIRECT", None)
    if flag is None:
        return None
    try:
        return os.open(path, os.O_RDONLY | flag)
    except OSError:
        return None


def pread_uncached(fd: int, at: int, n: int, buffer: AlignedBuffer) -> np.ndarray | None:
    """Bytes ``at .. at + n`` of the file, read with ``O_DIRECT`` (the pages around them, into
    ``buffer``; valid until its next read); None if the file ends before them."""
    lo, hi = at // ALIGN * ALIGN, -(-(at + n) // ALIGN) * ALIGN
    array = buffer.at_least(hi - lo)
    got = os.preadv(fd, [memoryview(array)[:hi - lo]], lo)
    if got < at + n - lo:
        return None
    return array[at - lo:at - lo + n]
