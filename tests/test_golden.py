"""Same seed, same results: the demo configuration's allocation, trajectories and losses equal
the recorded golden data (``tests/golden_data.py``; integers and ids exactly, floats to 1e-12
relative), at the default realism level (``test_golden_ideal.py``: at ``ideal``, whose data
were recorded before realism levels existed; a module of its own, so that the two demo runs
share the test workers)."""

import pytest
from golden_data import GOLDEN, demo_data, same_as_golden


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    return demo_data(tmp_path_factory.mktemp("golden") / "demo")


def test_the_demo_reproduces_its_golden_data(fresh):
    same_as_golden(fresh, GOLDEN)
