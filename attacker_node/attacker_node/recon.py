"""Switching-attack reconnaissance: a chirp through the compromised loads, and the
frequency-response estimate that picks the least-damped electromechanical mode.

Pure numpy/scipy; no rclpy.  Times in seconds, loads in MW, frequencies in Hz.
"""

from __future__ import annotations

import dataclasses

import numpy as np


def chirp_mw(t_s, amplitude_mw: float, f0_hz: float = 0.1, f1_hz: float = 3.0,
             duration_s: float = 60.0):
    """Linear chirp load, MW, from ``f0_hz`` to ``f1_hz`` over ``duration_s``.

    Parameters
    ----------
    t_s : float or array
        Time since the start of the reconnaissance, s.
    amplitude_mw : float
        Peak total load, MW (the chirp swings +- amplitude around zero).

    Returns
    -------
    float or ndarray, MW; zero outside ``[0, duration_s]``.
    """
    t = np.asarray(t_s, dtype=float)
    k = (f1_hz - f0_hz) / duration_s
    val = amplitude_mw * np.sin(2 * np.pi * (f0_hz * t + 0.5 * k * t * t))
    return np.where((t >= 0) & (t <= duration_s), val, 0.0)


def square_wave_mw(t_s, total_mw: float, freq_hz: float):
    """On/off switching load: ``total_mw`` during the first half of each period, else 0."""
    t = np.asarray(t_s, dtype=float)
    return np.where(np.mod(t * freq_hz, 1.0) < 0.5, total_mw, 0.0)


@dataclasses.dataclass(frozen=True)
class FrequencyResponse:
    """Estimated frequency response from the attack load to generator frequencies.

    Attributes
    ----------
    freq_hz : (k,) ndarray            analysis frequencies, Hz
    gain_hz_per_mw : (k,) ndarray     RMS over generators of |H_i(f)|, Hz/MW
    coherence : (k,) ndarray          mean magnitude-squared coherence
    peak_hz : float                   frequency of the largest resonance peak in the band
    """

    freq_hz: np.ndarray
    gain_hz_per_mw: np.ndarray
    coherence: np.ndarray
    peak_hz: float


def estimate_response(u_mw, y_hz, dt_s: float, band_hz=(0.2, 3.0),
                      segment_s: float = 20.0) -> FrequencyResponse:
    """H1 estimate ``S_yu / S_uu`` (Welch) of each generator's response to the load.

    Parameters
    ----------
    u_mw : (N,) array         total injected reconnaissance load, MW
    y_hz : (N, p) array       generator frequency deviations, Hz (mean removed here)
    dt_s : float              sample period, s
    band_hz : (float, float)  band in which the peak is searched, Hz
    segment_s : float         Welch segment length, s (frequency resolution 1/segment_s)
    """
    u = np.asarray(u_mw, dtype=float).ravel()
    y = np.asarray(y_hz, dtype=float)
    if y.ndim != 2 or y.shape[0] != u.size:
        raise ValueError(f"y_hz: expected shape ({u.size}, p), found {y.shape}")
    if u.size < 4 or not np.all(np.isfinite(u)) or not np.all(np.isfinite(y)):
        raise ValueError("u_mw, y_hz: need at least 4 finite samples")
    fs = 1.0 / dt_s
    nper = min(u.size, int(round(segment_s * fs)))
    y = y - y.mean(axis=0)
    import scipy.signal      # here, not at import: a static attacker never needs it (0.5 s)

    f, Suu = scipy.signal.welch(u, fs=fs, nperseg=nper)
    gains, cohs = [], []
    for i in range(y.shape[1]):
        _, Syu = scipy.signal.csd(u, y[:, i], fs=fs, nperseg=nper)
        _, Cyu = scipy.signal.coherence(u, y[:, i], fs=fs, nperseg=nper)
        gains.append(np.abs(Syu) / np.maximum(Suu, 1e-300))
        cohs.append(Cyu)
    gain = np.sqrt(np.mean(np.square(gains), axis=0))
    coh = np.mean(cohs, axis=0)
    inband = (f >= band_hz[0]) & (f <= band_hz[1])
    if not inband.any():
        raise ValueError(f"no analysis frequency in {band_hz} Hz; lengthen the record")
    # the largest resonance: a local maximum of the gain inside the band (the
    # governor response makes the gain rise again towards 0 Hz)
    idx = np.where(inband)[0]
    idx = idx[(idx > 0) & (idx < f.size - 1)]
    idx = idx[(gain[idx] >= gain[idx - 1]) & (gain[idx] >= gain[idx + 1])]
    if not idx.size:
        raise ValueError(f"no resonance in {band_hz} Hz: the response has no interior peak")
    peak = idx[np.argmax(gain[idx])]
    # parabolic interpolation of the peak on the log gain
    a, b, c = np.log(gain[peak - 1:peak + 2] + 1e-300)
    den = a - 2 * b + c
    shift = 0.5 * (a - c) / den if den != 0 else 0.0
    peak_hz = float(f[peak] + np.clip(shift, -0.5, 0.5) * (f[1] - f[0]))
    return FrequencyResponse(freq_hz=f, gain_hz_per_mw=gain, coherence=coh, peak_hz=peak_hz)
