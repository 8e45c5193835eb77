"""``ideal`` is the simulator before realism levels: the demo configuration at ``ideal`` equals
the golden data recorded before realism levels existed (``tests/golden/demo_ideal.npz``, never
re-recorded; ``tests/golden_data.py``)."""

import pytest
from golden_data import GOLDEN_IDEAL, demo_data, same_as_golden


@pytest.fixture(scope="module")
def fresh_ideal(tmp_path_factory):
    return demo_data(tmp_path_factory.mktemp("golden-ideal") / "demo", realism="ideal")


def test_the_ideal_level_reproduces_the_simulator_before_realism_levels(fresh_ideal):
    same_as_golden(fresh_ideal, GOLDEN_IDEAL)
