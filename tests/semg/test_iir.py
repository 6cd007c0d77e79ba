"""The sEMG chain's filters without scipy.signal give scipy.signal's bits (emgpost.semg.iir).

Design (Butterworth high-pass SOS, notch, tf2sos, the steady state), the zero-phase and causal
filtering and the Welch window of the mains check are compared with scipy.signal itself: on
generated signals always, and on the real recordings of ../shared/fixtures/third_party/semg
when they are there. Then a new interpreter runs the whole chain and must not have imported
scipy.signal.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import fft, signal

from emgpost.semg import filters, iir, quality
from emgpost.semg.envelope import channel_envelopes, channel_major

from ..conftest import ROOT

SEMG = Path(__file__).resolve().parents[2].parent / "shared" / "fixtures" / "third_party" / "semg"
RATES = (200.0, 500.0, 1000.0, 1000.3, 1926.0, 2000.0, 4000.0)


def scipy_sos(fs: float, o: filters.EmgChainOptions) -> np.ndarray:
    """The chain's sections as emgpost designed them with scipy.signal (before emgpost.semg.iir)."""
    sections = [signal.butter(o.highpass_order, o.highpass_hz, btype="highpass", fs=fs, output="sos")]
    if o.mains_hz is not None:
        nyq = fs / 2
        f0s = [o.mains_hz]
        if o.notch_harmonics:
            f0s = [o.mains_hz * k for k in range(1, int(nyq // o.mains_hz) + 1) if o.mains_hz * k < nyq * (1 - 1e-9)]
        for f0 in f0s:
            sections.append(signal.tf2sos(*signal.iirnotch(f0, o.notch_q * f0 / o.mains_hz, fs=fs)))
    return np.vstack(sections)


def scipy_filtered(x_t: np.ndarray, sos: np.ndarray, causal: bool) -> np.ndarray:
    if causal:
        zi = signal.sosfilt_zi(sos)[:, None, :] * x_t[:, 0][None, :, None]
        return signal.sosfilt(sos, x_t, axis=-1, zi=zi)[0]
    return signal.sosfiltfilt(sos, x_t, axis=-1)


@pytest.mark.parametrize("fs", RATES)
def test_butterworth_high_pass_sections_are_scipys_bits(fs: float) -> None:
    for order in range(1, 11):
        for hz in (5.0, 20.0, 45.0):
            want = signal.butter(order, hz, btype="highpass", fs=fs, output="sos")
            got = iir.butter_highpass_sos(order, hz, fs)
            np.testing.assert_array_equal(got, want, err_msg=f"order {order}, {hz} Hz at {fs} Hz")
            np.testing.assert_array_equal(iir.sosfilt_zi(got), signal.sosfilt_zi(want))


@pytest.mark.parametrize("fs", RATES)
def test_notch_and_its_section_are_scipys_bits(fs: float) -> None:
    for f0 in (50.0, 60.0, 100.0, 150.0, 180.0):
        if f0 >= fs / 2:
            continue
        for q in (10.0, 30.0, 90.0):
            b, a = iir.iirnotch(f0, q, fs)
            want_b, want_a = signal.iirnotch(f0, q, fs=fs)
            np.testing.assert_array_equal(b, want_b)
            np.testing.assert_array_equal(a, want_a)
            np.testing.assert_array_equal(iir.tf2sos(b, a), signal.tf2sos(want_b, want_a))


def test_pairing_of_arbitrary_zeros_and_poles_is_scipys() -> None:
    rng = np.random.default_rng(5)
    for n in range(1, 9):
        r = rng.uniform(0.2, 0.95, n)
        ang = rng.uniform(0.1, 3.0, n)
        half = r * np.exp(1j * ang)
        p = np.concatenate([half, half.conj(), [0.5]])
        z = np.concatenate([np.exp(1j * ang[: n // 2]), np.exp(-1j * ang[: n // 2]), -np.ones(3)])
        np.testing.assert_array_equal(iir.zpk2sos(z, p, 0.3), signal.zpk2sos(z, p, 0.3))


CHAINS = (
    filters.EmgChainOptions(),
    filters.EmgChainOptions(causal=True),
    filters.EmgChainOptions(mains_hz=60.0, notch_harmonics=True),
    filters.EmgChainOptions(mains_hz=None, highpass_order=7, highpass_hz=10.0),
)


@pytest.mark.parametrize("options", CHAINS, ids=["default", "causal", "60Hz-harmonics", "no-notch-order7"])
def test_filtered_generated_signals_are_scipys_bits(options: filters.EmgChainOptions) -> None:
    rng = np.random.default_rng(3)
    fs = 1000.0
    t = np.arange(20_000) / fs
    x = rng.normal(0, 30, (8, t.size)) * (1 + np.sin(2 * np.pi * 0.3 * t)) + 2048 + 40 * np.sin(2 * np.pi * 50 * t)
    sos = filters.chain_sos(fs, options)
    np.testing.assert_array_equal(sos, scipy_sos(fs, options))
    np.testing.assert_array_equal(filters.apply_filters(x, sos, options.causal), scipy_filtered(x, sos, options.causal))
    one = np.ascontiguousarray(x[:1])
    np.testing.assert_array_equal(
        filters.apply_filters(one, sos, options.causal), scipy_filtered(one, sos, options.causal)
    )


def test_block_filtering_keeps_scipys_state() -> None:
    """sosfilt with zi along axis 0 (streaming), block by block, is scipy's, state included."""
    rng = np.random.default_rng(4)
    sos = filters.chain_sos(1000.0)
    x = rng.normal(size=(3000, 4))
    zi_got = zi_want = iir.sosfilt_zi(sos)[:, :, None] * x[0][None, None, :]
    for a in range(0, 3000, 700):
        y_got, zi_got = iir.sosfilt(sos, x[a : a + 700], axis=0, zi=zi_got)
        y_want, zi_want = signal.sosfilt(sos, x[a : a + 700], axis=0, zi=zi_want)
        np.testing.assert_array_equal(y_got, y_want)
        np.testing.assert_array_equal(zi_got, zi_want)


@pytest.mark.parametrize(("nper", "fs"), [(2000, 1000.0), (400, 200.0), (3852, 1926.0), (17, 8.5), (2001, 1000.3)])
def test_welch_window_and_spectrum_are_scipys_bits(nper: int, fs: float) -> None:
    win, f = quality._welch_window(nper, fs)
    sft = signal.ShortTimeFFT(
        signal.get_window("hann_periodic", nper),
        nper - nper // 2,
        fs,
        fft_mode="onesided",
        mfft=nper,
        scale_to="psd",
        phase_shift=None,
    )
    np.testing.assert_array_equal(win, sft.win)
    np.testing.assert_array_equal(f, sft.f)
    d = np.random.default_rng(nper).normal(size=(3, 5, nper))
    np.testing.assert_array_equal(np.fft.rfft(d, n=nper, axis=-1), fft.rfft(d, n=nper, axis=-1))


def recordings() -> list[tuple[str, np.ndarray, float]]:
    """(name, (n, c) samples, fs) of the text recordings among the third-party fixtures (h5 needs h5py)."""
    out = []
    for name in ("emg.txt", "emg_1.txt"):
        out.append((f"biosppy/{name}", np.loadtxt(SEMG / "biosppy" / name, comments="#")[:, None], 1000.0))
    for name in ("right_12345-1_7_fist.txt", "right_12345-1_0_hibernation.txt"):
        d = np.loadtxt(SEMG / "myo_readings_dataset" / name, delimiter=",")
        out.append((f"myo/{name}", d[:, :8], 200.0))
    for p in sorted((SEMG / "libemg_contraction_intensity").glob("*.csv")):
        out.append((f"libemg/{p.name}", np.loadtxt(p, delimiter=","), 1000.0))
    return out


@pytest.mark.skipif(not SEMG.is_dir(), reason="third-party sEMG fixtures not present (../shared)")
def test_real_recordings_filter_and_envelope_as_with_scipy() -> None:
    """Every real recording through the chain: scipy.signal's filtered samples, to the last bit (1e-12 asked)."""
    checked = 0
    for name, x, fs in recordings():
        x_t = channel_major(x)
        for options in CHAINS:
            if options.mains_hz is not None and options.mains_hz >= fs / 2:
                continue
            sos = filters.chain_sos(fs, options)
            want = scipy_filtered(x_t, scipy_sos(fs, options), options.causal)
            got = filters.apply_filters(x_t, sos, options.causal)
            scale = float(np.max(np.abs(want)))
            assert float(np.max(np.abs(got - want))) <= 1e-12 * scale, (name, options)
            np.testing.assert_array_equal(got, want, err_msg=f"{name} {options}")
            env = channel_envelopes(x_t, fs, options)
            w = options.window_samples(fs)
            assert env.shape == x_t.shape and np.all(np.isfinite(env)) and w % 2 == 1
            checked += 1
    assert checked >= 30


CHAIN_RUN = """
import json, sys
import numpy as np
from emgpost.semg import iir
from emgpost.semg.calibration import calibrate
from emgpost.semg.emgsigma import sigma_from_emg
rng = np.random.default_rng(2)
fs = 1000.0
t = np.arange(20_000) / fs
gain = 1 + 9 * sum(((t > a) & (t < a + 2.0)) for a in (3.0, 9.0, 15.0))
mvc = rng.normal(0, 30, (t.size, 8)) * gain[:, None] + 2048
cal = calibrate(mvc, fs)
r = sigma_from_emg(rng.normal(0, 30, (t.size, 8)) + 2048, t, t[::10], cal)
mods = sorted(m for m in sys.modules if m == "scipy.signal" or m.startswith("scipy.signal."))
print(json.dumps({"mods": mods, "kernel": iir.kernel_source(), "n": int(r.sigma.size), "squeezes": len(cal.squeezes)}))
"""


def test_the_chain_runs_without_importing_scipy_signal() -> None:
    """σ from raw sEMG, calibration and mains check included, in a new interpreter: no scipy.signal package."""
    proc = subprocess.run(
        [sys.executable, "-c", CHAIN_RUN], capture_output=True, text=True, timeout=300, check=False, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["n"] == 2000 and got["squeezes"] == 3
    assert got["mods"] == ["scipy.signal._sosfilt"], got
    assert "loaded alone" in got["kernel"]
