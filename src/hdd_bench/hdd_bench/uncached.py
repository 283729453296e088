"""A file written past the page cache (``O_DIRECT``), for the bags.

A bag is written once, front to back, at 17.5 MB per simulated second, and read later if at
all.  Buffered, every byte is first copied into page-cache pages the kernel must find for it:
on a virtual machine whose host takes freed guest memory back (virtio-balloon free page
reporting), each of those pages is a fault on the host, and writing a bag ran at 30-500 MB/s
while the disk took 600-900 MB/s.  Written with ``O_DIRECT`` from one staging buffer that
is reused (so its memory stays mapped), the bytes go from that buffer to the device.

``O_DIRECT`` wants the buffer, the file offset and the length aligned to the device's block:
the file is staged in :data:`STAGE` bytes and written in whole pages; :meth:`UncachedFile.flush`
also writes the last partial page, zero-padded, and cuts the file back to its length, so after
each flush the file on disk is exactly what was written (the recorder flushes after every
chunk: a killed bench leaves whole chunks, as a buffered file would).  Where the filesystem
refuses ``O_DIRECT`` (some network and FUSE filesystems, other systems than Linux),
:func:`reopen_uncached` keeps the ordinary buffered file.
"""
from __future__ import annotations

import errno
import mmap
import os

ALIGN = 4096                 # bytes: a page, a multiple of every device's logical block size
STAGE = 4 << 20              # bytes staged before a write: 4 MiB


class UncachedFile:
    """Append-only binary file written with ``O_DIRECT`` from a staging buffer; the file-object
    calls the MCAP writer makes (``write``, ``tell``, ``flush``, ``close``) and the disk-full
    path's rewind (``seek`` back, ``truncate``)."""

    def __init__(self, fd: int, name: str, written: bytes = b""):
        self.fd, self.name = fd, name
        self._buf = mmap.mmap(-1, STAGE)       # page aligned, as O_DIRECT needs
        self._view = memoryview(self._buf)
        self._base = 0                         # file offset of the staging buffer's first byte
        self._fill = 0                         # bytes staged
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
                self._write_pages(STAGE)
                self._base += STAGE
                self._fill = 0
        return len(src)

    def fileno(self) -> int:
        return self.fd

    def tell(self) -> int:
        return self._base + self._fill

    def flush(self) -> None:
        """Put every byte written so far in the file: the whole pages, and the last partial page
        zero-padded, then the file cut back to its length; that page stays staged."""
        if self.closed or self._fill == 0:
            return
        padded = -(-self._fill // ALIGN) * ALIGN
        self._view[self._fill:padded] = bytes(padded - self._fill)
        self._write_pages(padded)
        os.ftruncate(self.fd, self.tell())
        whole = self._fill // ALIGN * ALIGN
        if whole:
            tail = self._fill - whole
            self._view[:tail] = self._view[whole:self._fill]
            self._base += whole
            self._fill = tail

    def seek(self, pos: int, whence: int = 0) -> int:
        """Back to ``pos`` (bytes from the start, at most :meth:`tell`): what was written after
        it is dropped from the staging buffer; :meth:`truncate` then cuts the file there."""
        if whence != 0 or not 0 <= pos <= self.tell():
            raise OSError(errno.EINVAL, f"{self.name}: an uncached file only seeks back, to 0..{self.tell()}")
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
        size = self.tell() if size is None else size
        os.ftruncate(self.fd, size)
        return size

    def close(self) -> None:
        if self.closed:
            return
        try:
            self.flush()
        finally:
            self.closed = True
            os.close(self.fd)
            self._view.release()
            self._buf.close()

    def _write_pages(self, length: int) -> None:
        done = 0
        while done < length:
            n = os.pwrite(self.fd, self._view[done:length], self._base + done)
            if n <= 0 or n % ALIGN:
                # a short write is the disk filling; the rest cannot follow at an unaligned offset
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), self.name)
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
