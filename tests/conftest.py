import numpy as np
import pytest

import rockid

TRUTH = np.array([-26.6667, 0.76485, -2.92173])  # Eq. (33)


@pytest.fixture(scope="session")
def delta80():
    """The paper's case: x0 = 0.1 rad, 30 s, dt = 0.01, noise-free."""
    return rockid.simulate("delta80", dt=0.01)


@pytest.fixture(scope="session")
def delta80_decay():
    """Decaying from 1.0 rad, cut before the limit cycle is reached (mu stays < 0)."""
    return rockid.simulate("delta80", dt=0.01, x0=1.0, t_end=8.0)
