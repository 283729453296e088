"""The seeded noise streams: the same samples however the caller takes them."""
import numpy as np
import pytest

from hdd_plant.noise import NOISE_BLOCK, NoiseStream


@pytest.mark.parametrize("width", [None, 2])
def test_one_at_a_time_and_in_blocks_give_the_same_samples(width):
    n = 2 * NOISE_BLOCK + 17            # across two refills
    blocks = NoiseStream(np.random.default_rng(5), 0.3, width).take(n)
    mixed = NoiseStream(np.random.default_rng(5), 0.3, width)
    got = []
    while len(got) < n:
        # singles, then a block, then singles again: the stream does not care
        got += [mixed.next() for _ in range(min(1000, n - len(got)))]
        if len(got) < n:
            got += list(map(tuple, mixed.take(min(333, n - len(got))))) if width else list(mixed.take(min(333, n - len(got))))
    assert np.array_equal(np.array(got, dtype=float), blocks)
    # numpy's normal sequence of that seed, scaled: however it is taken, in blocks larger than the
    # stream's own too
    shape = (n,) if width is None else (n, width)
    assert np.array_equal(blocks, np.random.default_rng(5).standard_normal(shape) * 0.3)
    big = NoiseStream(np.random.default_rng(5), 0.3, width)
    assert np.array_equal(np.concatenate([big.take(5), big.take(NOISE_BLOCK + 100), [big.next()],
                                          big.take(n - NOISE_BLOCK - 106)]), blocks)
    assert np.std(blocks) == pytest.approx(0.3, rel=0.05)


def test_no_noise_draws_nothing():
    rng = np.random.default_rng(1)
    s = NoiseStream(rng, 0.0, 2)
    assert s.next() == (0.0, 0.0) and not s.take(3).any()
    assert rng.standard_normal() == np.random.default_rng(1).standard_normal()
