"""The bags' file written past the page cache: whatever the pieces, the flushes and the rewinds,
the file holds exactly the bytes written, checked against the same bytes kept in memory."""
import errno
import os

import numpy as np
import pytest

from hdd_bench.uncached import ALIGN, STAGE, UncachedFile, reopen_uncached


def _open(path):
    f = reopen_uncached(open(path, "xb"))
    if not isinstance(f, UncachedFile):
        pytest.skip(f"{path.parent}: this filesystem refuses O_DIRECT")
    return f


def test_pieces_flushes_and_rewinds_leave_exactly_the_bytes_written(tmp_path):
    rng = np.random.default_rng(3)
    path = tmp_path / "f.mcap"
    f = _open(path)
    expected = bytearray()
    sizes = [1, 7, ALIGN - 1, ALIGN, ALIGN + 1, 3 * STAGE + 5, 100, STAGE - 3, 2 * ALIGN, 9]
    for i, n in enumerate(sizes):
        piece = rng.integers(0, 256, n, dtype=np.uint8)
        f.write(memoryview(piece) if i % 2 else piece.tobytes())
        expected += piece.tobytes()
        assert f.tell() == len(expected)
        if i % 3 == 2:
            f.flush()      # once a flush lands the file on disk is what was written, not a padded page more
            f.drain()
            assert os.path.getsize(path) == len(expected) and path.read_bytes() == bytes(expected)
    # back into an earlier, already written stretch (as the disk-full path rewinds a block), then on
    for back in (len(expected) - 5, len(expected) - STAGE - 123, 10):
        f.seek(back)
        f.truncate()
        del expected[back:]
        assert path.read_bytes() == bytes(expected)
        tail = rng.integers(0, 256, ALIGN + 17, dtype=np.uint8).tobytes()
        f.write(tail)
        expected += tail
    f.close()
    assert path.read_bytes() == bytes(expected)
    with pytest.raises(OSError):
        UncachedFile.seek(_open(tmp_path / "g"), 1)    # only back, never past the end


def test_a_bag_is_written_past_the_page_cache_where_the_filesystem_allows(tmp_path, monkeypatch):
    from hdd_bench.bag import RunBagWriter, read_run_bag
    from hdd_common.topics import TOPIC_BY_NAME
    _open(tmp_path / "probe").close()      # skips where O_DIRECT is refused

    def write(folder):
        w = RunBagWriter(folder / "b", [TOPIC_BY_NAME["/drive/pes"]], {"run_id": "x"})
        n = 30_000
        w.write_samples(np.arange(n, dtype=np.int64) * 50_000,
                        {"pes_adc": np.zeros(n), "pes": np.arange(n) * 1e-9, "track": np.zeros(n)})
        kind = type(w._writer.storage.bio)
        w.close({"status": "ok", "samples": n})
        return kind, read_run_bag(folder / "b")
    kind, bag = write(tmp_path / "direct")
    assert kind is UncachedFile
    assert np.array_equal(bag.signals["pes"], np.arange(30_000) * 1e-9)
    real_open = os.open

    def refuse(path, flags, *a):            # a filesystem without O_DIRECT: the buffered file stays
        if flags & os.O_DIRECT:
            raise OSError(errno.EINVAL, "Invalid argument")
        return real_open(path, flags, *a)
    monkeypatch.setattr(os, "open", refuse)
    kind2, bag2 = write(tmp_path / "buffered")
    assert kind2 is not UncachedFile
    assert (tmp_path / "buffered" / "b" / "b.mcap").read_bytes() == (tmp_path / "direct" / "b" / "b.mcap").read_bytes()


def test_a_chunk_read_past_the_page_cache_is_the_files_bytes(tmp_path):
    from hdd_bench.uncached import AlignedBuffer, open_uncached_read, pread_uncached
    data = np.random.default_rng(5).integers(0, 256, 3 * STAGE + 1234, dtype=np.uint8).tobytes()
    path = tmp_path / "r"
    path.write_bytes(data)
    fd = open_uncached_read(path)
    if fd is None:
        pytest.skip("this filesystem refuses O_DIRECT")
    try:
        buf = AlignedBuffer()
        for at, n in ((0, 10), (1, ALIGN), (ALIGN - 1, 2), (12345, STAGE + 7), (len(data) - 5, 5), (7, 2 * STAGE)):
            got = pread_uncached(fd, at, n, buf)
            assert got is not None and got.tobytes() == data[at:at + n], (at, n)
        assert pread_uncached(fd, len(data) - 5, 6, buf) is None        # past the end: cut short
    finally:
        os.close(fd)
