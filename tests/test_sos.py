"""The compiled second-order sections against scipy.signal.sosfilt: the same floats, bit for bit,
for several orders and kinds, and across block splits with the states carried."""
import numpy as np
import pytest
from scipy import signal

from hdd_common.sos import sosfilt


@pytest.mark.parametrize("design", [
    dict(N=2, Wn=1.0, btype="highpass"),               # the shaker's washout
    dict(N=4, Wn=[20.0, 800.0], btype="bandpass"),     # the random profile's band: four sections
    dict(N=7, Wn=3000.0, btype="lowpass"),             # an odd order: a first-order section
], ids=["washout", "band", "odd"])
def test_the_same_floats_as_scipy_in_any_blocks(design):
    sos = signal.butter(fs=20_000.0, output="sos", **design)
    rng = np.random.default_rng(3)
    # levels over many decades, so a reordered sum would show in the last bits
    x = rng.standard_normal(30_000) * np.exp(rng.uniform(-12, 12, 30_000))
    zi = rng.standard_normal((sos.shape[0], 2))
    want, want_zf = signal.sosfilt(sos, x, zi=zi)
    got, zf = sosfilt(sos, x, zi)
    assert np.array_equal(got, want) and np.array_equal(zf, want_zf)
    # in blocks of any size, the states carried from one to the next
    parts, z = [], zi
    for a, b in [(0, 1), (1, 2000), (2000, 2001), (2001, 30_000)]:
        y, z = sosfilt(sos, x[a:b], z)
        parts.append(y)
    assert np.array_equal(np.concatenate(parts), want) and np.array_equal(z, want_zf)


def test_the_initial_state_is_left_alone_and_bad_shapes_are_named():
    sos = signal.butter(2, 1.0, btype="highpass", fs=20_000.0, output="sos")
    zi = np.zeros((1, 2))
    sosfilt(sos, np.ones(100), zi)
    assert not zi.any()
    with pytest.raises(ValueError, match="zi must have shape"):
        sosfilt(sos, np.ones(3), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="x must be 1-D"):
        sosfilt(sos, np.ones((3, 2)), zi)
    with pytest.raises(ValueError, match="a0 = 1"):
        sosfilt(sos * 2.0, np.ones(3), zi)
