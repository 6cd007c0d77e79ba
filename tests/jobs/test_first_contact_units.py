"""First contact, the units: time in ms or ns, positions in mm, σ in percent, tolerances in mm, and what is the
input's fault, not emgpost's (exit 2, not 1); the plausibility checks on a joint demonstration (the table and its
check: tests/jobs/mistakes.py)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from .mistakes import (
    FAST,
    LOUD,
    OR_PASS,
    RUN,
    Row,
    back_t,
    check,
    csv,
    dup_t,
    few_sigma_out,
    ids,
    let_through,
    nan_x,
    out_and_back,
    read_as,
    set_field,
    unknown_sigma,
)

# a table, one mistake a row (two lines where it is long), left as written by the formatter
# fmt: off
ROWS: list[Row] = [
    # ---- time
    Row("duplicated timestamps", csv(edit=dup_t), RUN, 2, ["{name}", "duplicated timestamp", "timestamps must strictly increase"]),
    Row("time going backwards", csv(edit=back_t), RUN, 2, ["{name}", "decreasing timestamp", "timestamps must strictly increase"]),
    Row("time in ms (a 4 s demo read as 67 min at 0.1 Hz)", csv(scale={"t": 1000.0}),
        RUN, 2, ["{name}", "0.1 Hz, below 5 Hz", "is t in milliseconds? give it in seconds (divide by 1000)", OR_PASS]),
    Row("time in ns (ROS stamps)", csv(edit=lambda c: c.__setitem__("t", 1.7e18 + c["t"] * 1e9)),
        RUN, 2, ["{name}", "below 5 Hz", "is t in nanoseconds?", "divide by 1e+09"]),
    Row("time as absolute epoch seconds", csv(edit=lambda c: c.__setitem__("t", 1.7e9 + c["t"])), [*RUN, *FAST], 0, check=read_as(["x", "y", "z"])),
    Row("a genuinely slow recording (1 Hz)", csv(edit=lambda c: c.__setitem__("t", np.arange(len(c["t"])) * 1.0)),
        RUN, 2, ["{name}", "1 Hz, below 5 Hz", "record the pose at 5 Hz or more", OR_PASS]),
    Row("time in ms with --allow-implausible", csv(scale={"t": 1000.0}), [*LOUD, *FAST, "--allow-implausible"], 0, check=let_through("below 5 Hz")),
    # ---- positions
    Row("positions in mm", csv(scale={"x": 1e3, "y": 1e3, "z": 1e3}),
        RUN, 2, ["{name}", "positions span", "more than 20 m", "are they in mm? divide by 1000", OR_PASS]),
    Row("positions in cm", csv(scale={"x": 100.0, "y": 100.0, "z": 100.0}),
        RUN, 2, ["{name}", "more than 20 m", "are they in mm or cm? divide by 1000 or by 100"]),
    Row("NaN in a position", csv(edit=nan_x), RUN, 2, ["{name}", "column 'x': value is nan", "remove or repair those rows"]),
    # ---- stiffness σ
    Row("σ in percent", csv(scale={"sigma": 100.0}),
        RUN, 2, ["{name}", "every value of the sigma column lies outside [0, 1]", "is it in percent? divide by 100", OR_PASS]),
    Row("σ in percent with --allow-implausible", csv(scale={"sigma": 100.0}),
        [*LOUD, *FAST, "--allow-implausible"], 0, check=let_through("outside \\[0, 1\\]")),
    Row("a few σ outside [0, 1]: unknown there, not an error", csv(edit=few_sigma_out), [*RUN, *FAST], 0, check=unknown_sigma(3)),
    Row("σ with an offset, all negative", csv(edit=lambda c: c.__setitem__("sigma", c["sigma"] * 10 - 20)),
        RUN, 2, ["{name}", "lies outside [0, 1]", "rescale it"]),
    # ---- tolerances
    Row("--rho-min 5 --rho-max 25 meant as mm", csv(),
        [*RUN, "--rho-min", "5", "--rho-max", "25"], 2,
        ["{name}", "ρ_min (--rho-min, rho_min) = 5 m is larger than the whole path", "give them in metres (--rho-min 0.005 --rho-max 0.025)", OR_PASS]),
    Row("rho_min in mm through --set", csv(),
        [*RUN, "--set", "rho_min=5", "--set", "rho_max=25"], 2, ["{name}", "is larger than the whole path", "--rho-min 0.005"]),
    Row("rho_min > rho_max", csv(), [*RUN, "--rho-min", "0.03", "--rho-max", "0.01"], 2, ["--rho-min (0.03 m) is larger than --rho-max (0.01 m); swap them"]),
    Row("a unit in a number ('5mm')", csv(), [*RUN, "--rho-min", "5mm"], 2, ["'5mm' is not a valid float", "emgpost run --help"]),
    # ---- exit 2 for what is the input's, not emgpost's: these exited 1
    Row("a path that turns straight back, run time-optimal", csv(edit=out_and_back),
        [*RUN, *FAST, "--time-law", "time-optimal"], 2, ["{name}", "--time-law time-optimal", "cusp", "smooth the fit more"]),
    Row("a demonstration faster than the Panda's limits", csv(edit=lambda c: c.__setitem__("t", c["t"] / 100)),
        [*RUN, *FAST, "-e", "poses-csv", "--export-option", "poses-csv.limits=panda"], 2, ["{name}", "exceeds the Panda limit 1.7", "slow the playback down"]),
    Row("a clock jump to 1e308 s in the last row", csv(text=set_field(401, 0, "1e308")),
        RUN, 2, ["{name}", "the 400 samples span 1e+308 s", "check the t column"]),
    # the rate or the span: either refusal names the file
    Row("timestamps 1e-300 s apart", csv(edit=lambda c: c.__setitem__("t", np.arange(len(c["t"])) * 1e-300)), RUN, 2, ["{name}"]),
]
# fmt: on


@pytest.mark.parametrize("row", ROWS, ids=ids(ROWS))
def test_first_contact(row: Row, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    check(row, tmp_path, capsys)


def test_joint_demonstrations_get_the_rate_and_sigma_checks_only() -> None:
    """Radians are not metres: a 30 rad joint excursion and ρ_min above it pass; 2 Hz and σ in percent do not."""
    from emgpost.errors import InputError
    from emgpost.job import JobOptions
    from emgpost.jobs import plausible
    from emgpost.types import Demonstration

    t = np.arange(400) / 100.0
    q = np.column_stack([30.0 * t / t[-1], 0.001 * np.sin(t)])
    wide = Demonstration(t=t, q=q, axes=("joint_1", "joint_2"), kind="joint", sigma=np.full(400, 0.5))
    assert plausible.check("j.bag", JobOptions(rho_min=5.0, rho_max=25.0), wide) == []
    percent = dataclasses.replace(wide, sigma=np.full(400, 50.0))
    with pytest.raises(InputError, match=r"j\.bag: every value of the σ signal lies outside \[0, 1\] \(σ runs 50–50\)"):
        plausible.check("j.bag", JobOptions(), percent)
    slow = Demonstration(t=t * 50.0, q=q, axes=("joint_1", "joint_2"), kind="joint")
    with pytest.raises(InputError, match=r"j\.bag: samples 0\.5 s apart \(median\), 2 Hz, below 5 Hz"):
        plausible.check("j.bag", JobOptions(), slow)
    flat = Demonstration(t=t, q=np.column_stack([30.0 * t / t[-1], 0.0 * t]), axes=("x", "y"))
    with pytest.raises(InputError, match=r"p\.csv: positions span 30 m, more than 20 m"):
        plausible.check("p.csv", JobOptions(), flat)
    notes = plausible.check("p.csv", JobOptions(allow_implausible=True), flat)
    assert notes == ["warning: positions span 30 m, more than 20 m (accepted: --allow-implausible)"]
