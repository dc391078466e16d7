"""Evaluation metrics on hand-made curves."""

import numpy as np

from facedit_models.evaluate import closure_events, hf_share, jerk, merged_runs, rates


def test_closure_events_with_tolerance_and_merging():
    gt = np.ones(40)
    gt[5:8] = 0.0
    gt[20:23] = 0.0
    pred = np.ones(40)
    pred[6:7] = 0.0            # same closure
    pred[8:9] = 0.0            # flicker, merged with the one before
    pred[30:32] = 0.0          # hallucinated
    assert merged_runs(pred, 0.5, 2) == [(6, 9), (30, 32)]
    n, tp, fp = closure_events(gt, pred, 0.5)
    assert (n, tp, fp) == (2, 1, 1)
    tpr, fpr, n = rates([(gt, pred)], 0.5)
    assert tpr == 0.5 and fpr == 0.5 and n == 2


def test_hf_share_and_jerk():
    t = np.arange(300) / 30
    slow, fast = np.sin(2 * np.pi * 1 * t), np.sin(2 * np.pi * 6 * t)
    assert hf_share(slow, 30) < 1e-6 * hf_share(fast, 30)
    assert jerk(fast[None]) > jerk(slow[None])
