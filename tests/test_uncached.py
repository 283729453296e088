"""The bags' file written past the page cache: whatever the pieces, the flushes and the rewinds,
the file holds exactly the bytes written, checked against the same bytes kept in memory."""
import errno
import os

import numpy as np
import pytest

from hdd_bench.bags.uncached import ALIGN, STAGE, UncachedFile, reopen_uncached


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
    from hdd_bench.bags.reader import read_run_bag
    from hdd_bench.bags.writer import RunBagWriter
    from hdd_common.topics import TOPIC_BY_NAME
    _open(tmp_path / "probe").close()      # skips where O_DIRECT is refused

    def write(folder):
        w = RunBagWriter(folder / "b", [TOPIC_BY_NAME["/drive/pes"]], {"run_id": "x"})
        n = 30_000
        w.write_samples(np.arange(n, dtype=np.int64) * 50_000,
                        {"pes_adc": np.zeros(n), "pes": np.arange(n) * 1e-9, "track": np.zeros(n)})
        kind = type(w._writer.file)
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
    from hdd_bench.bags.uncached import AlignedBuffer, open_uncached_read, pread_uncached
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


def test_a_block_the_disk_refuses_behind_the_writer_is_taken_back_whole(tmp_path, monkeypatch):
    """A block's pages are written while the next block is simulated, so a full disk is found a block
    late: that block is then taken back, with its samples and message counts (and what the writer
    kept of it in memory), and the bag says so."""
    import yaml

    import hdd_bench.bags.uncached as uncached
    from hdd_bench.bags.reader import read_run_bag
    from hdd_bench.bags.writer import DiskFull, RunBagWriter
    from hdd_common.topics import TOPIC_BY_NAME
    _open(tmp_path / "probe").close()
    real = uncached._pwrite_pages
    n = 20_000                                 # 2.6 MB of /drive/pes per block

    def block(w, k):
        k0 = k * n
        w.write_samples((k0 + np.arange(n, dtype=np.int64)) * 50_000,
                        {"pes_adc": np.zeros(n), "pes": (k0 + np.arange(n)) * 1e-9, "track": np.zeros(n)})

    for settle in ("next block", "close"):
        budget = [3 << 20]     # the device takes 3 MiB of pages, is full once, then has the reserve given back

        def pwrite(fd, view, at, name, budget=budget):
            budget[0] -= len(view)
            if budget[0] < 0:
                budget[0] = 1 << 30
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), name)
            real(fd, view, at, name)
        monkeypatch.setattr(uncached, "_pwrite_pages", pwrite)
        path = tmp_path / settle.replace(" ", "_")
        w = RunBagWriter(path, [TOPIC_BY_NAME["/drive/pes"]], {"run_id": "x"}, keep={"pes"})
        block(w, 0)
        block(w, 1)                            # handed over: the disk's refusal is still to come
        assert w.samples == 2 * n
        if settle == "next block":
            with pytest.raises(DiskFull, match=f"keeps the {n} whole samples"):
                block(w, 2)
            status = {"status": "failed: disk full", "samples": w.samples, "sim_time_s": w.samples * 5e-5}
        else:
            status = {"status": "ok", "samples": 2 * n, "sim_time_s": 2 * n * 5e-5}
        w.close(status)
        monkeypatch.setattr(uncached, "_pwrite_pages", real)
        bag = read_run_bag(path)
        assert bag.status.get("samples") == n, (settle, bag.status)
        assert bag.status["sim_time_s"] == pytest.approx(n * 5e-5)
        assert bag.status["status"].startswith("failed: disk full"), bag.status
        assert np.array_equal(bag.signals["pes"], np.arange(n) * 1e-9)
        # what the writer kept in memory for a summary lost the block with the bag
        assert np.array_equal(w.kept().signals["pes"], bag.signals["pes"]) and w.kept().status == bag.status
        meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
        assert counts["/drive/pes"] == n and meta["message_count"] == sum(counts.values())
