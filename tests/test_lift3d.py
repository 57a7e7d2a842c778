"""The 2D-to-3D predictor: invariances of the virtual-camera features, the
analytic depth, and end-to-end accuracy on training poses."""
import warnings

import numpy as np
import pytest

from stages import lift3d
from stages.body import quaternion as quat
from stages.body import skeleton as sk
from stages.body.camera import Camera, orbit_camera
from stages.body.state2d import states_from_pose
from stages.mocap import clip_path, read_clip


@pytest.fixture(scope="module")
def walk():
    return read_clip(clip_path("humanoid3d_walk"), name="humanoid3d_walk").Y


def rotated(cam: Camera, rotvec) -> Camera:
    """The same camera centre, turned by a rotation (and with another focal length)."""
    from scipy.spatial.transform import Rotation
    Rr = Rotation.from_rotvec(rotvec).as_matrix()
    K = cam.K.copy()
    K[0, 0] = K[1, 1] = 900.0
    R = Rr @ cam.R
    return Camera(cam.width, cam.height, K, R, -R @ cam.centre)


def test_features_do_not_depend_on_camera_rotation_or_focal(walk):
    cam = orbit_camera(walk[0, :3], 40, 15, 5)
    other = rotated(cam, [0.05, -0.1, 0.3])            # pan, tilt and roll
    f1, _, _ = lift3d.image_features(states_from_pose(walk, cam), cam)
    f2, _, _ = lift3d.image_features(states_from_pose(walk, other), other)
    # equal up to the scale of a part being taken at the mean of its endpoint rays
    np.testing.assert_allclose(f1, f2, atol=1e-3)


def test_root_position_solved_exactly_from_true_2d(walk):
    cam = orbit_camera(walk[0, :3] + [0.5, 0, 0.3], 120, 20, 6)
    X = states_from_pose(walk, cam)
    feats, R_v, ends_v = lift3d.image_features(X, cam)
    # the true orientation relative to the virtual camera, and the true theta
    g = quat.from_matrix(R_v @ cam.R @ quat.to_matrix(walk[:, 3:7]))
    Y = lift3d.PosePredictor(None, None).to_world(walk[:, 7:], g, R_v, ends_v, cam)
    np.testing.assert_allclose(Y[:, :3], walk[:, :3], atol=1e-6)
    np.testing.assert_allclose(sk.forward_kinematics(Y).markers,
                               sk.forward_kinematics(walk).markers, atol=1e-6)


def test_predictor_fits_training_poses(walk):
    pairs = lift3d.training_pairs(walk, lift3d.ViewSampling(views_per_pose=16))
    assert pairs.features.shape == (2 * len(walk) * 16, 50)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pred = lift3d.fit_predictor(pairs, 4, 1.0, 6, 1.0, max_iter=20)
    cam = orbit_camera(walk[:, :3].mean(0), 70, 10, 5)
    Yp = pred.predict(states_from_pose(walk, cam), cam)
    err = np.linalg.norm(sk.forward_kinematics(Yp).markers
                         - sk.forward_kinematics(walk).markers, axis=-1).mean()
    assert err < 0.06, err
    S = pred.sample(states_from_pose(walk[:3], cam), cam, 5, np.random.default_rng(0))
    assert S.shape == (3, 5, 47)
    np.testing.assert_allclose(np.linalg.norm(S[..., 3:].reshape(3, 5, 11, 4), axis=-1), 1)


def test_proposals_from_beliefs_take_the_whole_pose_draws_when_given():
    from stages.lift3d import proposals_from_beliefs

    class Recorder:
        """A predictor whose samples carry the torso u of the 2D pose they came from."""

        def sample(self, X, camera, n, rng):
            return np.repeat(X[:, 0, 0], n)[:, None] * np.ones((1, 47))

    rng = np.random.default_rng(0)
    X_map = np.zeros((10, 5))
    X_map[0, 0] = 1.0
    states = np.zeros((10, 4, 5))
    states[0, :, 0] = [10.0, 11.0, 12.0, 13.0]            # the torso's belief particles
    weights = np.full((10, 4), 0.25)
    joint = np.zeros((3, 10, 5))
    joint[:, 0, 0] = [100.0, 101.0, 102.0]                # whole-pose draws
    u = proposals_from_beliefs(Recorder(), X_map, states, weights, None, 5, 2, False, rng,
                               joint)[:, 0]
    assert u[0] == 1.0 and len(u) == 10                   # the MAP first, 2 samples each
    assert set(u[2:]) <= {100.0, 101.0, 102.0}
    u = proposals_from_beliefs(Recorder(), X_map, states, weights, None, 5, 2, False, rng)[:, 0]
    assert set(u[2:]) <= {10.0, 11.0, 12.0, 13.0}          # without them: the part beliefs
