"""Labelled frames (--labels): the file, part states from markers, the colour model from
them and the view sequence held to their left and right."""
import json

import numpy as np
import pytest

from monopose_cli.labels import read_labels, write_labels
from stages.body.camera import orbit_camera
from stages.body.skeleton import MARKER_INDEX, PART_MIRROR, rest_pose
from stages.body.state2d import markers2d_from_states, states_from_markers2d, states_from_pose
from stages.errors import InputError
from stages.limbs2d import mirror_view
from stages.nbp2d import choose_views, label_log_prior, labelled_states


def _seen(azimuth=30.0, distance=5.0):
    """A standing walker's frame (feet on the ground), its camera and true 2D states."""
    from stages.mocap import clip_path, read_clip
    Y = read_clip(clip_path("walker/turn_left0")).Y[0]
    cam = orbit_camera(Y[:3], azimuth, 10.0, distance)
    return Y, cam, states_from_pose(Y[None], cam)[0]


def test_labels_file_round_trip_and_order(tmp_path):
    m = np.arange(3 * 15 * 2, dtype=float).reshape(3, 15, 2)
    m[1, 4] = np.nan                                        # a marker not seen
    write_labels(tmp_path / "l.json", [7, 2, 5], m)
    lab = read_labels(tmp_path / "l.json", 10)
    np.testing.assert_array_equal(lab.frames, [2, 5, 7])  # ascending
    np.testing.assert_array_equal(lab.markers2d, m[[1, 2, 0]])
    assert len(lab.digest) == 16
    doc = json.loads((tmp_path / "l.json").read_text())
    assert doc["frames"][1]["markers2d"][4] is None
    with pytest.raises(InputError, match="l.json: every entry needs a 'frame' in 0..6"):
        read_labels(tmp_path / "l.json", 7)                # frame 7 is past the video
    doc["frames"][0]["frame"] = 5
    (tmp_path / "twice.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="twice.json: frame 5 is labelled twice"):
        read_labels(tmp_path / "twice.json", 10)
    doc["names"] = doc["names"][::-1]
    (tmp_path / "names.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="names.json: 'names' must be"):
        read_labels(tmp_path / "names.json", 10)
    with pytest.raises(InputError, match="nope.json: cannot read"):
        read_labels(tmp_path / "nope.json", 10)


def test_states_from_markers_invert_the_markers_of_states():
    # a person at one scale: the states' markers give the states back (the head's
    # axis through the head marker to the head top, f from the pixel length)
    from stages.body.state2d import endpoints_from_states, states_from_endpoints
    Y, cam, X = _seen()
    # the projected body at one scale (each part's f rescaled so its endpoints stay)
    X = states_from_endpoints(endpoints_from_states(X), np.full(10, X[:, 3].mean()))
    m = markers2d_from_states(X)
    back = states_from_markers2d(m, X[0, 3])
    np.testing.assert_allclose(back, X, atol=1e-9)
    m[MARKER_INDEX["left_wrist"]] = np.nan
    part = states_from_markers2d(m, 100.0)
    assert np.isnan(part[3]).all() and np.isfinite(part[np.arange(10) != 3]).all()


def test_labelled_scale_from_the_feet_on_the_ground():
    # the labelled person's scale (px per metre) from the calibrated camera: the feet on
    # the ground put it at its depth; the true parts' scales are within a few percent
    for azimuth, distance in ((30.0, 5.0), (100.0, 8.0)):
        Y, cam, X = _seen(azimuth, distance)
        got = labelled_states(markers2d_from_states(X)[None], cam)[0]
        assert np.allclose(got[:, 3], np.median(X[:, 3]), rtol=0.06), (got[0, 3], X[:, 3])
        # without the ankles: the torso's length (upright, little foreshortened)
        m = markers2d_from_states(X)
        m[MARKER_INDEX["left_ankle"]] = np.nan
        torso = labelled_states(m[None], cam)[0]
        assert abs(torso[0, 3] / X[0, 3] - 1) < 0.1


def test_a_labelled_frame_holds_the_view_sequence_to_its_left_and_right():
    # every frame offers a reading and its left/right-exchanged mirror (same score);
    # continuity alone cannot tell the two tracks apart; a label at frame 3 can, and
    # carries to every frame
    rng = np.random.default_rng(0)
    T = 8
    _, _, X = _seen()
    maps = []
    for t in range(T):
        Xt = X.copy()
        Xt[:, :2] += t * 2.0 + rng.normal(0, 0.1, (10, 2))
        maps.append(np.stack([Xt, Xt[list(PART_MIRROR)]]))
    maps = np.array(maps)                                         # (T, 2, 10, 5)
    views = np.tile([2, mirror_view(2)], (T, 1))
    scores = np.zeros((T, 2))
    markers = markers2d_from_states(maps)                         # (T, 2, 15, 2)
    for k in (0, 1):
        prior = label_log_prior(markers, np.array([3]), markers[3:4, k], 10.0)
        assert prior[3, k] == 0 and prior[3, 1 - k] < -10 and not prior[[0, 5]].any()
        path = choose_views(views, scores + prior, 20.0, maps, 8.0)
        np.testing.assert_array_equal(path, np.full(T, k))


def test_colour_model_leaves_out_parts_not_labelled():
    from stages.proposals import fit_colour_model
    H, W = 120, 160
    lab = np.zeros((H, W, 3), np.float32)
    lab[:, :80] = [60.0, 40.0, 10.0]                             # left half: one colour
    lab[:, 80:] = [30.0, -20.0, -30.0]
    fg = np.ones((H, W), np.float32)
    X = np.full((10, 1, 5), np.nan)
    X[0, 0] = [40.0, 60.0, np.pi / 2, 100.0, 0.5]                # the torso, left half
    model = fit_colour_model([lab], [fg], [X])
    np.testing.assert_allclose(model.means[0], [60.0, 40.0, 10.0], atol=1e-6)
    np.testing.assert_allclose(model.means[1:], np.tile(model.fg_mean, (9, 1)))


def test_labelled_frames_in_the_trackers_combination():
    # track3d.label_log_prior: 0 for the pose that projects onto the labels, the
    # Gaussian's value for labels 5 px off (3, 4) on every marker; a missing marker is
    # left out; in combine_runs the labelled frame takes the candidate that fits them
    from stages.body.skeleton import forward_kinematics, mirror_pose
    from stages.track3d import combine_runs, label_log_prior
    Y, cam, _ = _seen()
    Ym = mirror_pose(Y[None])[0]                             # left and right exchanged
    T = 5
    poses = np.stack([np.stack([Y, Ym])] * T)                # (T, 2, 47)
    exact = cam.project(forward_kinematics(Y[None]).markers)[0]      # (15, 2)
    labels = np.stack([exact, exact + [3.0, 4.0]])
    labels[1, 2] = np.nan
    prior = label_log_prior(poses, cam, np.array([1, 3]), labels, 10.0)
    assert prior.shape == (T, 2) and not prior[[0, 2, 4]].any()
    assert prior[1, 0] == pytest.approx(0.0, abs=1e-9)
    assert prior[3, 0] == pytest.approx(-0.5 * 14 * 25 / 100)
    assert prior[1, 1] < -10                                 # the exchanged limbs
    ll = np.zeros((T, 2))
    ll[:, 1] = 1.0                                           # the images favour the mirror
    assert (combine_runs(poses, ll, 0.4) == 1).all()
    np.testing.assert_array_equal(combine_runs(poses, ll + prior, 0.4), np.zeros(T))
