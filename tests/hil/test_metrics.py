"""The section-5 metrics on hand-made signals: what each returns, and for a diverged estimate."""
import warnings

import numpy as np

from hil.metrics import disturbance_error_ratio


def test_disturbance_error_ratio_is_rms_error_over_rms_truth_after_settling():
    t = np.arange(0.0, 2.0, 1e-3)
    truth = np.column_stack([np.sin(10 * t), 2 * np.cos(5 * t), np.ones_like(t)])
    estimate = truth + np.where(t[:, None] < 1.0, 100.0, 0.1)    # wild before settling: ignored
    got = disturbance_error_ratio(t, estimate, truth, settle_s=1.0)
    ss = t >= 1.0
    want = 0.1 / np.sqrt(np.mean(truth[ss] ** 2, axis=0))
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_a_diverged_estimate_reads_inf_without_a_warning():
    t = np.arange(0.0, 2.0, 1e-3)
    truth = np.ones((t.size, 3))
    estimate = truth.copy()
    estimate[-5:, 1] = 1e200                                      # a faulted run's observer
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = disturbance_error_ratio(t, estimate, truth)
    assert got[0] == 0.0 and got[2] == 0.0
    assert got[1] == float("inf")


def test_a_zero_truth_gives_nan_not_a_division_error():
    t = np.arange(0.0, 2.0, 1e-3)
    got = disturbance_error_ratio(t, np.ones((t.size, 3)), np.zeros((t.size, 3)))
    assert all(np.isnan(g) for g in got)
