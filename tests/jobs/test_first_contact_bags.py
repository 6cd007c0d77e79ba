"""First contact, bags and MCAP files: typo'd topics and reader options, units on the wire, real third-party bags,
recordings without stiffness and tolerances they cannot meet (the table and its check: tests/jobs/mistakes.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from .mistakes import FAST, LOUD, RUN, Row, arm, bag, check, csv, ids, read_as, tight_everywhere, turtles

# a table, one mistake a row (two lines where it is long), left as written by the formatter
# fmt: off
ROWS: list[Row] = [
    # ---- bags and MCAP
    Row("a typo'd pose topic (ROS 1 bag)", bag("demo.bag"),
        [*RUN, "--reader-option", "pose_topic=/robot/pse"], 2, ["{name}", "pose_topic='/robot/pse': no such topic", "did you mean '/robot/pose'?"]),
    Row("a typo'd reader option (ROS 1 bag)", bag("demo.bag"),
        [*RUN, "--reader-option", "pose_topc=/robot/pose"], 2, ["{name}", "unknown reader option(s) pose_topc", "did you mean 'pose_topic'?"]),
    Row("a relative topic name (ROS 1 bag): taken", bag("demo.bag"),
        [*RUN, *FAST, "--reader-option", "pose_topic=robot/pose"], 0, check=read_as(["x", "y", "z"])),
    Row("σ topic in percent (rosbag2, MCAP storage)", bag("rec", "ros2-mcap", sigma_scale=100.0),
        RUN, 2, ["{name}", "every value of the sigma topic /emg/sigma lies outside [0, 1]", "is it in percent? divide by 100"]),
    Row("positions in mm (plain MCAP, JSON)", bag("demo.mcap", "mcap-json", q_scale=1000.0), RUN, 2, ["{name}", "are they in mm? divide by 1000"]),
    Row("constant_sigma in percent (ROS 1 bag)", bag("demo.bag"),
        [*RUN, "--reader-option", "constant_sigma=50"], 2, ["{name}", "constant_sigma=50 must be in [0.0, 1.0]", "give constant_sigma=0.5"]),
    Row("real turtlesim bag, a typo'd topic", turtles,
        [*RUN, "--reader-option", "pose_topic=/turtle1/pse"], 2, ["example.bag", "no such topic", "did you mean '/turtle1/pose'?"]),
    Row("real turtlesim bag, as the README says", turtles,
        [*RUN, "--reader-option", "pose_topic=/turtle1/pose", "--reader-option", "constant_sigma=0.5", "-c", "box"], 0, check=read_as(["x", "y"], rows=1344)),
    # ---- no stiffness, and tolerances the recording cannot meet
    Row("an arm bag with poses only, no EMG and no sigma topic (ROS 1)", arm("ros1", "panda.bag"), LOUD, 0, check=tight_everywhere("constant_sigma=")),
    Row("an arm recording as plain MCAP with no stiffness", arm("mcap-ros2", "panda.mcap"), LOUD, 0, check=tight_everywhere("sigma_topic=")),
    Row("a CSV without a sigma column", csv(take=("t", "x", "y", "z")), [*LOUD, *FAST], 0, check=tight_everywhere("sigma")),
    Row("an orientation tolerance of 0.001 deg, below a real arm's noise", arm("ros1", "panda.bag"),
        [*RUN, "--orientation-tol-deg", "0.001,0.002"], 2, ["{name}", "orientation fit is infeasible", "--orientation-tol-deg", "is the smallest value"]),
    Row("a position tolerance of 1 um on a hand-guided path", csv(),
        [*RUN, *FAST, "--rho-min", "1e-6", "--rho-max", "2e-6"], 2, ["{name}", "position fit is infeasible", "--rho-min", "mm"]),
]
# fmt: on


@pytest.mark.parametrize("row", ROWS, ids=ids(ROWS))
def test_first_contact(row: Row, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    check(row, tmp_path, capsys)
