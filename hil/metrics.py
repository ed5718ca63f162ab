"""Tracking and effort metrics of the paper's section 5, computed from ground truth.

RMSE      sqrt(mean(e^2))                      (true root mean square)
MAE       mean(|e|)                            (what the paper's printed "RMSE" formula computes)
IATER     integral |de/dt| dt = total variation of e
IAOCD     integral |dI/dt| dt = total variation of the valve current
Error e = gamma - gamma_d against the desired trajectory itself (not the TD output), both
at the instant the plant was sampled: a sample a late SYNC took is compared with the
reference at its own time (``reference_at``), not at its substep's grid time.
"""
from __future__ import annotations

import numpy as np


def _tv(x: np.ndarray) -> np.ndarray:
    return np.abs(np.diff(x, axis=0)).sum(axis=0)


def tracking_metrics(t: np.ndarray, gamma: np.ndarray, gamma_d: np.ndarray, current: np.ndarray,
                     settle_s: float = 1.0) -> dict:
    e = gamma - gamma_d
    ss = t >= settle_s - 1e-12
    if not np.any(ss):
        raise ValueError(f"no samples after t = {settle_s:g} s: run longer than the settling time")
    out = {
        "rmse_rad": np.sqrt(np.mean(e**2, axis=0)),
        "mae_rad": np.mean(np.abs(e), axis=0),
        "iater": _tv(e),
        "iaocd": _tv(current),
        "rmse_ss_rad": np.sqrt(np.mean(e[ss] ** 2, axis=0)),
        "mae_ss_rad": np.mean(np.abs(e[ss]), axis=0),
        "max_abs_error_ss_rad": np.max(np.abs(e[ss]), axis=0),
        "iater_ss": _tv(e[ss]),
        "iaocd_ss": _tv(current[ss]),
    }
    return {k: [float(x) for x in v] for k, v in out.items()}


def reference_at(table: np.ndarray, t_s, h: float) -> np.ndarray:
    """The reference angles (n, 3) at sample times ``t_s`` (s) from the (m, 3, 3) table of
    [joint][pos, vel, acc] on the grid of ``h`` (hdfra_rt.reference.reference_table):
    second order from the nearest grid point, so |dt| <= h / 2 and the error is the
    jerk's, ~ jerk h^3 / 48 (1e-10 rad for the paper's trajectory at h = 1 ms).

    Why: the plant is sampled when a SYNC arrives. A SYNC that leaves 3 ms late (a stalled
    loop) samples the arm 3 ms further along its path; against the reference of the grid
    time that reads as the trajectory's travel over those 3 ms (6e-3 rad at 2 rad/s), an
    error of the timing, not of the tracking."""
    table = np.asarray(table, dtype=float)
    t_s = np.asarray(t_s, dtype=float)
    k = np.clip(np.rint(t_s / h).astype(np.int64), 0, table.shape[0] - 1)
    dt = (t_s - k * h)[:, None]
    return table[k, :, 0] + dt * table[k, :, 1] + 0.5 * dt * dt * table[k, :, 2]


def lowpass(x: np.ndarray, dt: float, fc_hz: float) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth low-pass along axis 0."""
    from scipy.signal import butter, filtfilt

    b, a = butter(2, fc_hz / (0.5 / dt))
    return filtfilt(b, a, x, axis=0)


def disturbance_error_ratio(t, estimate, truth, settle_s=1.0, band_hz=None, dt=None) -> list[float]:
    """RMS(estimate - truth) / RMS(truth) per joint over t >= settle_s (optionally both
    low-passed at band_hz, the SRS time scale)."""
    est, tru = np.asarray(estimate), np.asarray(truth)
    if band_hz:
        est, tru = lowpass(est, dt, band_hz), lowpass(tru, dt, band_hz)
    ss = t >= settle_s
    with np.errstate(over="ignore"):    # an estimate that diverged (a faulted run) reads inf
        num = np.sqrt(np.mean((est[ss] - tru[ss]) ** 2, axis=0))
        den = np.sqrt(np.mean(tru[ss] ** 2, axis=0))
    return [float(n / d) if d > 0 else float("nan") for n, d in zip(num, den)]


def grid_offsets(t, k, h: float) -> np.ndarray:
    """How far each sample time ``t`` lies from its substep ``k`` on the grid of ``h``,
    with the grid's own offset (the median) taken out (s)."""
    off = np.asarray(t, dtype=float) - np.asarray(k, dtype=float) * h
    return off - np.median(off) if off.size else off


def offset_stats_us(off) -> dict:
    """Sampling-time offsets (s, centred) as us figures: std, and p50 / p99 / max of
    their magnitude. One form for a real-time run's measured jitter and a replayed one."""
    dev = np.abs(off) * 1e6
    return {"n": int(dev.size), "std": float(np.std(off) * 1e6), "p50": float(np.percentile(dev, 50)),
            "p99": float(np.percentile(dev, 99)), "max": float(dev.max())}
