"""Figures of merit computed from traces."""
import numpy as np


def overshoot_percent(t_s, theta_deg, theta_final_deg, t_after=0.0):
    """Largest excursion beyond the final angle, in % of the final deflection.

    ``100 (max |theta| - |theta_final|) / |theta_final|`` over ``t >= t_after``. This is
    how the paper's "amplitude reduction" of the position responses is read here (it is
    largest for the shortest pulse, as the paper's 15.4 % at T0 = 0.1 s and 1.5 % at
    0.3 s are); the paper does not define the term.
    """
    t_s, th = np.asarray(t_s), np.asarray(theta_deg)
    sel = t_s >= t_after
    sign = np.sign(theta_final_deg) or 1.0
    peak = np.max(sign * th[sel])
    return float(100.0 * (peak - abs(theta_final_deg)) / abs(theta_final_deg))


def peaks_of_deviation(t_s, signal, final):
    """Successive local maxima of ``|signal - final|`` (times and values)."""
    d = np.abs(np.asarray(signal) - final)
    idx = np.flatnonzero((d[1:-1] > d[:-2]) & (d[1:-1] >= d[2:])) + 1
    return np.asarray(t_s)[idx], d[idx]
