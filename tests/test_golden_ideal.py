"""``ideal`` is the simulator before realism levels: the demo configuration at ``ideal`` equals
the golden data recorded before realism levels existed (``tests/golden/demo_ideal.npz``, never
re-recorded; ``tests/golden_data.py``).

The data were recorded in an earlier environment. With the MuJoCo the project now pins (4.2.0)
the MuJoCo patch's tips differ from them by at most 1.7e-7 mm (5e-8 relative), while everything
else, the fast field (the same golf on numpy alone) and the losses included, still agrees to
1e-12: a difference of MuJoCo's floating point.  So the MuJoCo patch's tips
are held to 1e-6 mm (1 nm), a thousandth of the metrology's noise: the same simulator, not
another one."""

import pytest
from golden_data import GOLDEN_IDEAL, demo_data, same_as_golden


@pytest.fixture(scope="module")
def fresh_ideal(tmp_path_factory):
    return demo_data(tmp_path_factory.mktemp("golden-ideal") / "demo", realism="ideal")


def test_the_ideal_level_reproduces_the_simulator_before_realism_levels(fresh_ideal):
    same_as_golden(fresh_ideal, GOLDEN_IDEAL, atol={"position-patch/tip_xyz_mm": 1e-6})
