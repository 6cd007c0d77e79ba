"""The sEMG path: raw armband EMG to the stiffness index σ on the pose clock (paper sec. II).

By concern, in the order the data flows:

- :mod:`~emgpost.semg.iir`: the IIR design (Butterworth high-pass, notch, second-order
  sections) and the zero-phase and causal filtering, scipy.signal's bits without its import;
- :mod:`~emgpost.semg.filters`: the per-channel filters (notch, high-pass), the
  chain's options and its causal latency;
- :mod:`~emgpost.semg.envelope`: the RMS envelope of each filtered channel and their sum;
- :mod:`~emgpost.semg.quality`: NaN, flat and clipped channels, mains interference;
- :mod:`~emgpost.semg.calibration`: e_max from an MVC recording's envelope;
- :mod:`~emgpost.semg.emgsigma`: σ = Σe / e_max on the pose clock (:func:`~emgpost.semg.emgsigma.sigma_from_emg`);
- :mod:`~emgpost.semg.streaming`: σ live, block by block, and the feedback level;
- :mod:`~emgpost.semg.stage`: the job's σ stage (a σ column or raw sEMG, with its typed
  :class:`~emgpost.semg.stage.SigmaReport`).

Each module imports only the ones above it in this list (and the face).
Imports only the face, and never scipy.signal: its import would cost a job with raw
sEMG more than the rest of its imports together (tests/semg/test_iir.py).
"""
