"""The sEMG path: raw armband EMG to the stiffness index σ on the pose clock (paper sec. II).

By concern, in the order the data flows:

- :mod:`~emgpost.semg.chain`: the per-channel filter chain (notch, high-pass,
  RMS envelope) and its causal latency;
- :mod:`~emgpost.semg.calibration`: e_max from an MVC recording;
- :mod:`~emgpost.semg.quality`: NaN, flat and clipped channels, mains interference;
- :mod:`~emgpost.semg.sigma`: σ = Σe / e_max on the pose clock (:func:`~emgpost.semg.sigma.sigma_from_emg`);
- :mod:`~emgpost.semg.streaming`: σ live, block by block, and the feedback level;
- :mod:`~emgpost.semg.stage`: the job's σ stage (a σ column or raw sEMG, with its manifest report).

Imports only the face. The scipy modules are imported when a function runs,
not with the package (``emgpost --help`` stays light, tests/test_startup.py).
"""
