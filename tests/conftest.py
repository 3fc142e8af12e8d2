import numpy as np
import pytest

import softtip_pin as st


@pytest.fixture(scope="session")
def arm():
    return st.load_arm()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
