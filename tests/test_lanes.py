"""The four-lane sums against the scalar loops they stand for, to the last bit, and against numpy."""
import numpy as np
import pytest
from numba import errors, njit

from hdd_common.lanes import dot_lanes, lane_blocks, matvec_lanes


def scalar_matvec(m, x):
    """Each row summed over the columns in order, from 0.0: the plant's update as it was written."""
    out = np.zeros(m.shape[0])
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            out[i] += m[i, j] * x[j]
    return out


def scalar_dot4(a, b):
    """The dot product in four interleaved partial sums, the tail into the first, as the FxLMS's
    filters summed before they ran on vectors."""
    s = [0.0, 0.0, 0.0, 0.0]
    whole = a.size - a.size % 4
    for i in range(whole):
        s[i % 4] += a[i] * b[i]
    for i in range(whole, a.size):
        s[0] += a[i] * b[i]
    return (s[0] + s[1]) + (s[2] + s[3])


@pytest.mark.parametrize("rows, cols", [(1, 1), (3, 5), (4, 7), (5, 2), (8, 3), (12, 9), (18, 21), (4, 18)])
def test_matvec_lanes_gives_the_scalar_rows_bit_for_bit(rows, cols):
    rng = np.random.default_rng(rows * 100 + cols)
    m = rng.standard_normal((rows, cols)) * 10.0 ** rng.integers(-6, 6, (rows, cols))
    x = rng.standard_normal(cols)
    blocks = lane_blocks(m)
    assert blocks.shape == (-(-rows // 4), cols, 4) and blocks.flags.c_contiguous
    out = np.full(blocks.shape[0] * 4, np.nan)
    matvec_lanes(blocks, x, out)
    assert np.array_equal(out[:rows], scalar_matvec(m, x))
    assert np.allclose(out[:rows], m @ x, rtol=1e-12, atol=1e-12 * np.abs(m).max())
    assert np.all(out[rows:] == 0.0), "the padding rows are zero"


@pytest.mark.parametrize("n", [0, 1, 3, 4, 5, 7, 8, 40, 323])
def test_dot_lanes_gives_the_four_partial_sums_bit_for_bit(n):
    rng = np.random.default_rng(n)
    a, b = rng.standard_normal(n), rng.standard_normal(n) * 1e-3
    assert dot_lanes(a, b) == scalar_dot4(a, b)
    assert dot_lanes(a, b) == pytest.approx(float(np.dot(a, b)), rel=1e-12, abs=1e-15)


def test_dot_lanes_takes_a_slice_of_a_longer_line():
    line = np.arange(20.0)
    h = np.linspace(-1.0, 1.0, 9)

    @njit
    def windowed(line, start, h):
        return dot_lanes(h, line[start:start + h.size])
    for start in range(0, 11):
        assert windowed(line, start, h) == scalar_dot4(h, line[start:start + 9])


def test_sizes_that_do_not_match_are_refused():
    with pytest.raises(ValueError, match="same size"):
        dot_lanes(np.ones(4), np.ones(5))
    blocks = lane_blocks(np.ones((5, 3)))
    with pytest.raises(ValueError, match="one value per column"):
        matvec_lanes(blocks, np.ones(4), np.zeros(8))
    with pytest.raises(ValueError, match="padded row"):
        matvec_lanes(blocks, np.ones(3), np.zeros(5))


def test_strided_arrays_are_refused_at_compile_time():
    a = np.ones(16)
    with pytest.raises(errors.TypingError):
        dot_lanes(a[::2], a[::2])
    with pytest.raises(ValueError, match="a matrix"):
        lane_blocks(np.ones(3))
