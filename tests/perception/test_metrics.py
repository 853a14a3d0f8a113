import numpy as np

from perception.metrics import gt_in_top_n, rotation_errors_deg, size_errors_cm, summarize, translation_errors_cm
from sim.geometry import euler_to_matrix


def test_errors_and_accuracies_hand_made():
    R_gt = np.broadcast_to(np.eye(3), (4, 3, 3))
    R_pred = euler_to_matrix(np.array([[0, 0, np.radians(3)], [0, 0, np.radians(30)], [np.radians(8), 0, 0], [0, 0, 1.0]]))
    sym = np.array([False, True, False, True])
    rot = rotation_errors_deg(R_pred, R_gt, sym)
    np.testing.assert_allclose(rot, [3, 0, 8, 0], atol=1e-9)
    tr = translation_errors_cm(np.array([[0.01, 0, 0], [0.03, 0, 0], [0.0, 0.015, 0], [0, 0, 0.06]]), np.zeros((4, 3)))
    np.testing.assert_allclose(tr, [1, 3, 1.5, 6])
    m = summarize(rot, tr, np.zeros(4))
    assert m["acc_5deg2cm"] == 25.0 and m["acc_5deg5cm"] == 50.0 and m["acc_10deg2cm"] == 50.0 and m["acc_10deg5cm"] == 75.0
    assert abs(m["rot_err_deg_median"] - 1.5) < 1e-9 and m["gt_in_topn_rot"] is None
    assert m["rot_err_deg_max"] == 8.0 and m["trans_err_cm_max"] == 6.0
    assert abs(m["rot_err_deg_p99"] - (3 + 0.97 * 5)) < 1e-9  # linear interpolation between the two largest
    assert set(m) == {"rot_err_deg_mean", "rot_err_deg_median", "trans_err_cm_mean", "acc_5deg2cm", "acc_5deg5cm",
                      "acc_10deg2cm", "acc_10deg5cm", "gt_in_topn_rot", "gt_in_topn_trans", "size_err_cm_mean",
                      "rot_err_deg_p99", "rot_err_deg_max", "trans_err_cm_p99", "trans_err_cm_max"}


def test_size_and_topn():
    np.testing.assert_allclose(size_errors_cm(np.array([[[0.1, 0.2, 0.3]]]), np.array([[[0.11, 0.2, 0.27]]])), [4 / 3])
    top = np.zeros((2, 6, 3), dtype=int)
    top[:, :, 0] = [1, 2, 3, 4, 5, 6]
    gt = np.array([[1, 2, 3, 4, 5, 6], [1, 2, 9, 4, 5, 6]])
    r, t = gt_in_top_n(top, gt)
    assert r.tolist() == [True, False] and t.tolist() == [True, True]
