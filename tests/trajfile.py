"""trajectory.json read and evaluated exactly as the file says, with numpy and scipy only (no emgpost).

What a user of the file writes: the schema (schemas/trajectory.schema.json, package data) is
checked first, then ``time_mapping`` gives u(t) and its derivatives by the formulas it prints, and
``scipy.interpolate.BSpline(knots, control_points, degree)`` gives s(u) and its derivatives.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
from scipy.interpolate import BSpline

SCHEMA = json.loads(resources.files("emgpost.schemas").joinpath("trajectory.schema.json").read_text("utf-8"))


def load(path: Path) -> dict[str, Any]:
    """trajectory.json, validated against the shipped schema."""
    doc = json.loads(path.read_text(encoding="utf-8"))
    jsonschema.validate(doc, SCHEMA)
    return doc


def u_of_t(doc: dict[str, Any], t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, du/dt, d²u/dt²) at robot times ``t`` [s], by the formulas ``time_mapping`` prints."""
    tm = doc["time_mapping"]
    t = np.asarray(t, dtype=np.float64)
    if tm["kind"] == "linear":  # u = clip((t - t0) / (t1 - t0), 0, 1)
        span = tm["t1"] - tm["t0"]
        return np.clip((t - tm["t0"]) / span, 0, 1), np.full_like(t, 1 / span), np.zeros_like(t)
    assert tm["kind"] == "piecewise-quadratic", tm["kind"]
    T, U, UD, UDD = (np.asarray(tm[k], dtype=np.float64) for k in ("t", "u", "ud", "udd"))
    tau = np.clip(t - tm["t0"], 0, T[-1])
    i = np.minimum(np.searchsorted(T, tau, side="right") - 1, len(T) - 2)  # the largest i with t[i] <= tau
    d = tau - T[i]
    return np.clip(U[i] + UD[i] * d + UDD[i] * d**2 / 2, 0, 1), UD[i] + UDD[i] * d, UDD[i]


def evaluate(doc: dict[str, Any], t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position, velocity, acceleration) at robot times ``t``, in the file's units per second."""
    s = BSpline(np.asarray(doc["knots"]), np.asarray(doc["control_points"]), doc["degree"])
    u, ud, udd = u_of_t(doc, t)
    d1, d2 = s.derivative(1)(u), s.derivative(2)(u)
    return s(u), d1 * ud[:, None], d2 * (ud * ud)[:, None] + d1 * udd[:, None]


def rpy(doc: dict[str, Any], t: np.ndarray) -> np.ndarray:
    """The fitted local roll-pitch-yaw [rad] at robot times ``t`` (the orientation spline at the same u)."""
    o = doc["orientation"]
    return BSpline(np.asarray(o["knots"]), np.asarray(o["control_points"]), o["degree"])(u_of_t(doc, t)[0])


def check_continuity(doc: dict[str, Any]) -> None:
    """A piecewise-quadratic table ends each interval at the next row's u and du/dt."""
    tm = doc["time_mapping"]
    if tm["kind"] == "linear":
        return
    T, U, UD, UDD = (np.asarray(tm[k], dtype=np.float64) for k in ("t", "u", "ud", "udd"))
    dt = np.diff(T)
    assert T[0] == 0 and np.all(dt > 0) and U[0] == 0 and U[-1] == 1 and len(UDD) == len(T) - 1
    assert tm["t1"] == tm["t0"] + T[-1] or abs(tm["t1"] - tm["t0"] - T[-1]) <= 1e-12 * T[-1]
    assert np.abs(U[:-1] + UD[:-1] * dt + UDD * dt**2 / 2 - U[1:]).max() <= 1e-12
    assert np.abs(UD[:-1] + UDD * dt - UD[1:]).max() <= 1e-9 * np.abs(UD).max()
