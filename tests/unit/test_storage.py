import numpy as np
import pytest

from ermrl.replay import Storage


def filled(capacity: int, n: int) -> Storage:
    s = Storage(capacity, obs_dim=2, act_dim=1)
    for i in range(n):
        s.add(np.full(2, i), np.full(1, i), float(i), np.full(2, i + 1), i % 7 == 0)
    return s


def test_rank_zero_is_newest_before_wrap():
    s = filled(10, 4)
    assert len(s) == 4
    np.testing.assert_array_equal(s.gather(np.arange(4)).reward, [3, 2, 1, 0])


def test_wrap_around_keeps_the_last_capacity_items():
    s = filled(10, 25)
    assert len(s) == 10 and s.count == 25 and s.ptr == 5
    np.testing.assert_array_equal(s.gather(np.arange(10)).reward, np.arange(24, 14, -1))
    # spec 9.3: slot of the i-th newest = (ptr - i) mod C
    np.testing.assert_array_equal(s.slots(np.arange(10)), (5 - np.arange(1, 11)) % 10)


def test_fields_stay_aligned_and_float32():
    s = filled(8, 13)
    b = s.gather(np.array([0, 3, 7]))
    assert b.weight is None  # a plain buffer gives no importance weights
    for x in b[:5]:
        assert x.dtype == np.float32
    np.testing.assert_array_equal(b.obs[:, 0], b.reward)
    np.testing.assert_array_equal(b.next_obs[:, 0], b.reward + 1)
    np.testing.assert_array_equal(b.action[:, 0], b.reward)
    np.testing.assert_array_equal(b.terminated, (b.reward % 7 == 0).astype(np.float32))


def test_capacity_must_be_positive():
    with pytest.raises(ValueError):
        Storage(0, 1, 1)
