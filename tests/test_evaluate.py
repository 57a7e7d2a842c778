"""Marker metrics against values worked by hand."""
import numpy as np
from scipy.spatial.transform import Rotation

from stages.evaluate import error_summary, marker_errors, procrustes_align


def test_errors_by_hand():
    gt = np.zeros((1, 15, 3))
    est = np.zeros((1, 15, 3))
    est[0, :, 0] = 3.0          # everything 3 mm off along x
    est[0, 5, 1] = 4.0          # left_wrist: (3, 4, 0) off -> 5 mm
    s = error_summary(est, gt)
    assert s["mean_mm"] == np.float64((14 * 3 + 5) / 15)
    # relative: the pelvis shift (3, 0, 0) is removed, only the wrist's 4 mm stays
    assert abs(s["rel_mm"] - 4 / 15) < 1e-12
    assert s["per_marker_mm"]["left_wrist"] == 5.0
    assert marker_errors(est, gt).shape == (1, 15)


def test_procrustes_undoes_a_similarity_transform():
    rng = np.random.default_rng(0)
    gt = rng.normal(size=(2, 15, 3)) * 300
    R = Rotation.from_rotvec([0.3, -1.0, 0.5]).as_matrix()
    est = 1.3 * gt @ R.T + [10, -20, 500]
    np.testing.assert_allclose(procrustes_align(est, gt), gt, atol=1e-8)
    assert error_summary(est, gt)["pa_mm"] < 1e-6
    # a reflection is not a rotation: Procrustes cannot undo it
    mirrored = gt * [1, 1, -1]
    assert error_summary(mirrored, gt)["pa_mm"] > 10
