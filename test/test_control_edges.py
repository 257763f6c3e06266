"""Edges of the small control rules: the freshness slack, the stamp-skew bounds and the workspace box messages."""

import re

import numpy as np
import pytest

from coupled_ds_ros.control.inputs import is_fresh
from coupled_ds_ros.control.target_tracker import DropReason, judge_stamp
from coupled_ds_ros.control.workspace import Workspace


def test_an_input_exactly_the_timeout_plus_the_one_nanosecond_slack_old_is_still_fresh():
    edge_s = 1.0 + 1e-9  # received at 0: the age is exactly timeout_s + the slack, with no rounding
    assert is_fresh(0.0, edge_s, 1.0)
    assert not is_fresh(0.0, float(np.nextafter(edge_s, 2.0)), 1.0)


def test_a_stamp_exactly_max_skew_ahead_or_behind_is_accepted():
    assert judge_stamp(1.0, 1.5, 0.5) == (1.5, None)  # age exactly −max_skew_s: not in the future
    assert judge_stamp(1.5, 1.0, 0.5) == (1.0, None)  # age exactly max_skew_s: not too old
    assert judge_stamp(1.0, 1.5 + 2**-52, 0.5) == (None, DropReason.STAMP_IN_FUTURE)
    assert judge_stamp(1.5 + 2**-52, 1.0, 0.5) == (None, DropReason.STAMP_TOO_OLD)


def test_an_unstamped_message_is_refused_by_default():
    assert judge_stamp(3.0, 0.0, 0.5) == (None, DropReason.UNSTAMPED)
    assert judge_stamp(3.0, 0.0, 0.5, allow_unstamped=True) == (3.0, None)


@pytest.mark.parametrize("axis, lo, hi", [("x", "x_min_m", "x_max_m"), ("y", "y_min_m", "y_max_m"),
                                          ("z", "table_z_m", "z_max_m")])
def test_an_empty_workspace_box_is_refused_naming_the_axis(axis, lo, hi):
    with pytest.raises(ValueError, match=re.escape(f"empty workspace box ({axis}: min 0.5 m ≥ max 0.5 m)")):
        Workspace(**{lo: 0.5, hi: 0.5})


def test_every_empty_axis_of_the_workspace_box_is_listed_separated_by_semicolons():
    msg = "empty workspace box (x: min 1.0 m ≥ max 0.0 m; y: min 1.0 m ≥ max 0.0 m)"
    with pytest.raises(ValueError, match=f"^{re.escape(msg)}$"):
        Workspace(x_min_m=1.0, x_max_m=0.0, y_min_m=1.0, y_max_m=0.0)
