import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_angles(rng, rows, half, lo=np.pi / 6, hi=np.pi / 3):
    shape = (rows, 2 * half + 1)
    return rng.uniform(lo, hi, shape), rng.uniform(lo, hi, shape)
