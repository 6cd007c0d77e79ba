"""The compiled fit loop of ``emgpost.engine.prefix`` (prefixkernel.c). Every array is C-contiguous float64 or int64."""

import numpy as np

def fit_batch(
    pre: np.ndarray,
    starts: np.ndarray,
    block: np.ndarray,
    u: np.ndarray,
    q0: np.ndarray,
    qn: np.ndarray,
    ns: np.ndarray,
    basis: np.ndarray,
    k: int,
    p: np.ndarray,
    cond: np.ndarray,
    /,
) -> None: ...
def build(u: np.ndarray, w: np.ndarray, qt: np.ndarray, starts: np.ndarray, k: int, pre: np.ndarray, /) -> None: ...
def errors(
    u: np.ndarray,
    qt: np.ndarray,
    p: np.ndarray,
    off: np.ndarray,
    ns: np.ndarray,
    basis: np.ndarray,
    idx: np.ndarray,
    out: np.ndarray,
    /,
) -> None: ...
def moments(
    pre: np.ndarray,
    starts: np.ndarray,
    block: np.ndarray,
    u: np.ndarray,
    q0: np.ndarray,
    a: np.ndarray,
    z: np.ndarray,
    m_of: np.ndarray,
    j_of: np.ndarray,
    k: int,
    mom: np.ndarray,
    qmom: np.ndarray,
    /,
) -> None: ...
def windows(
    pre: np.ndarray,
    starts: np.ndarray,
    block: np.ndarray,
    u: np.ndarray,
    q0: np.ndarray,
    qn: np.ndarray,
    basis: np.ndarray,
    k: int,
    qt: np.ndarray,
    c0: np.ndarray,
    c1: np.ndarray,
    c2: np.ndarray,
    centre: np.ndarray,
    root_e: float,
    ns: np.ndarray,
    js: np.ndarray,
    e: np.ndarray,
    err: np.ndarray,
    cond: np.ndarray,
    /,
) -> None: ...
