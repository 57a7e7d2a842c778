"""Skeleton, forward kinematics, quaternions, camera and the 2D state X."""
import json

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stages.body import quaternion as quat
from stages.body import skeleton as sk
from stages.body.camera import camera_from_dict, load_camera, look_at, orbit_camera
from stages.body.state2d import endpoints_from_states, states_from_pose
from stages.errors import InputError
from stages.mocap import read_clip, clip_path

M = sk.MARKER_INDEX


def test_rest_pose_markers_by_hand():
    m = sk.forward_kinematics(sk.rest_pose()).markers[0]
    # URDF offsets times 0.25: chest 0.944604, neck 0.895576, head 0.7 (sphere centre)
    np.testing.assert_allclose(m[M["thorax"]], [0, 0.25 * (0.944604 + 0.895576), 0], atol=1e-12)
    np.testing.assert_allclose(m[M["head"]], [0, 0.460045 + 0.175, 0], atol=1e-6)
    np.testing.assert_allclose(m[M["right_hip"]], [0, 0, 0.084887], atol=1e-6)
    np.testing.assert_allclose(m[M["left_ankle"]],
                               [0, -0.25 * (1.686184 + 1.639480), -0.084887], atol=1e-6)
    np.testing.assert_allclose(m[M["right_shoulder"]],
                               [-0.02405, 0.236151 + 0.2435, 0.18311], atol=1e-5)
    np.testing.assert_allclose(m[M["right_wrist"]][1],
                               0.236151 + 0.2435 - 0.25 * (1.099152 + 1.035788), atol=1e-6)


def test_hand_rotated_elbow_and_root():
    y = sk.rest_pose()
    y[sk.theta_slice("right_elbow")] = quat.about_z(np.pi / 2)   # 90 deg about local z
    m = sk.forward_kinematics(y).markers[0]
    elbow = m[M["right_elbow"]]
    # the forearm (0, -0.258947, 0) rotated +90 deg about z becomes (+0.258947, 0, 0)
    np.testing.assert_allclose(m[M["right_wrist"]] - elbow, [0.258947, 0, 0], atol=1e-6)
    # turning the whole body 90 deg about world y maps +z (right) to +x
    y2 = sk.rest_pose()
    y2[3:7] = [np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0]
    y2[0:3] = [1, 2, 3]
    m2 = sk.forward_kinematics(y2).markers[0]
    np.testing.assert_allclose(m2[M["right_hip"]], [1 + 0.084887, 2, 3], atol=1e-6)


def test_fk_agrees_with_pybullet():
    pybullet = pytest.importorskip("pybullet")
    import pybullet_data
    clip = read_clip(clip_path("humanoid3d_dance_b"), name="humanoid3d_dance_b")
    rows = json.loads(open(clip.source).read())["Frames"]
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        h = pybullet.loadURDF(pybullet_data.getDataPath() + "/humanoid/humanoid.urdf",
                              globalScaling=0.25, physicsClientId=cid)
        idx = {pybullet.getJointInfo(h, i, physicsClientId=cid)[12].decode(): i
               for i in range(pybullet.getNumJoints(h, physicsClientId=cid))}
        from stages.mocap import ROW_LAYOUT
        markers = sk.forward_kinematics(clip.Y).markers
        for t in (0, 70, 140):
            r = np.array(rows[t])
            pybullet.resetBasePositionAndOrientation(h, r[1:4], [*r[5:8], r[4]],
                                                     physicsClientId=cid)
            for name, (s, w) in ROW_LAYOUT.items():
                if name in idx:
                    v = r[s:s + w]
                    pybullet.resetJointStateMultiDof(
                        h, idx[name], [v[1], v[2], v[3], v[0]] if w == 4 else [v[0]],
                        physicsClientId=cid)
            for marker in ("thorax", "left_wrist", "right_elbow", "left_knee", "right_ankle",
                           "right_shoulder", "left_hip"):
                link = "neck" if marker == "thorax" else marker
                pos = pybullet.getLinkState(h, idx[link], computeForwardKinematics=True,
                                            physicsClientId=cid)[4]
                np.testing.assert_allclose(markers[t, M[marker]], pos, atol=1e-6)
    finally:
        pybullet.disconnect(cid)


def test_mirror_reflects_markers_and_swaps_sides():
    rng = np.random.default_rng(1)
    y = sk.rest_pose(4)
    y[:, :3] = rng.normal(size=(4, 3))
    for s in range(3, 47, 4):
        q = rng.normal(size=(4, 4))
        y[:, s:s + 4] = q / np.linalg.norm(q, axis=1, keepdims=True)
    m = sk.forward_kinematics(y).markers
    mm = sk.forward_kinematics(sk.mirror_pose(y)).markers
    reflected = m * [1, 1, -1]
    np.testing.assert_allclose(mm, reflected[:, list(sk.MARKER_MIRROR)], atol=1e-9)


def test_quaternion_helpers():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 6, 4))
    ra, rb = quat.to_rotation(a), quat.to_rotation(b)
    np.testing.assert_allclose(quat.to_matrix(quat.multiply(a, b)),
                               (ra * rb).as_matrix(), atol=1e-9)
    q = quat.normalise(a)
    assert np.all(quat.align_signs(q)[:, 0] >= 0)
    # the same rotation either way
    np.testing.assert_allclose(quat.to_matrix(quat.align_signs(q)), quat.to_matrix(q),
                               atol=1e-12)
    ref = np.array([0, 0, 0, -1.0])
    assert np.all(np.sum(quat.align_signs(q, ref) * ref, axis=1) >= 0)
    np.testing.assert_allclose(quat.about_z(np.pi)[..., [0, 3]], [0, 1], atol=1e-12)
    np.testing.assert_allclose(quat.align_signs(-q), quat.align_signs(q))
    # rotation vectors of all sizes, tiny ones (the series) included, against scipy
    rv = rng.normal(size=(7, 3)) * np.array([3.0, 1.0, 0.1, 1e-3, 1e-7, 1e-9, 0.0])[:, None]
    from scipy.spatial.transform import Rotation
    np.testing.assert_allclose(quat.from_rotvec(rv),
                               quat.from_rotation(Rotation.from_rotvec(rv)), atol=1e-15)
    assert quat.from_rotvec(rv.reshape(7, 1, 3)).shape == (7, 1, 4)


CAM = {"width": 640, "height": 480, "K": [[500, 0, 320], [0, 400, 240], [0, 0, 1]],
       "R": np.eye(3).tolist(), "t": [0, 0, 5]}


def test_projection_hand_worked():
    cam = camera_from_dict(CAM)
    # X = (1, -0.5, 0) -> camera (1, -0.5, 5) -> (500*0.2 + 320, 400*-0.1 + 240)
    np.testing.assert_allclose(cam.project(np.array([[1.0, -0.5, 0.0]])), [[420, 200]])
    np.testing.assert_allclose(cam.project(np.array([0.0, 0.0, 0.0])), [320, 240])
    assert np.isnan(cam.project(np.array([0.0, 0.0, -6.0]))).all()   # behind


def test_distortion_matches_opencv():
    d = dict(CAM, dist=[-0.2, 0.05, 0.001, -0.002, 0.01])
    cam = camera_from_dict(d)
    pts = np.random.default_rng(0).uniform(-1, 1, (50, 3))
    ref, _ = cv2.projectPoints(pts, np.zeros(3), cam.t, cam.K, cam.dist)
    np.testing.assert_allclose(cam.project(pts), ref[:, 0], atol=1e-6)
    np.testing.assert_allclose(cam.normalised(cam.project(pts)),
                               (pts[:, :2] / (pts[:, 2:] + 5)), atol=1e-5)


@pytest.mark.parametrize("change, message", [
    ({"K": None}, "no 'K'"),
    ({"K": [[1, 0], [0, 1]]}, "'K' has shape"),
    ({"R": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}, "not a rotation"),
    ({"R": [[2, 0, 0], [0, 0.5, 0], [0, 0, 1]]}, "not a rotation"),
    ({"t": [0, float("nan"), 1]}, "non-finite"),
    ({"K": [[-5, 0, 320], [0, 400, 240], [0, 0, 1]]}, "focal lengths must be positive"),
    ({"width": 0}, "'width' must be a positive integer"),
    ({"dist": [0, 0, 0]}, "'dist' has shape"),
])
def test_bad_camera_files(tmp_path, change, message):
    d = dict(CAM)
    for k, v in change.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    p = tmp_path / "camera.json"
    p.write_text(json.dumps(d))
    with pytest.raises(InputError, match=message) as e:
        load_camera(p)
    assert str(p) in str(e.value)


def test_camera_file_round_trip(tmp_path):
    cam = orbit_camera([1, 0.9, 0], 30, 10, 5)
    cam.save(tmp_path / "c.json")
    back = load_camera(tmp_path / "c.json")
    np.testing.assert_allclose(back.R, cam.R)
    np.testing.assert_allclose(back.project([1, 0.9, 0]), [319.5, 239.5], atol=1e-9)


def test_look_at_axes():
    cam = look_at([0, 0, 0], [0, 0, -5])        # looking along world -z, up +y
    np.testing.assert_allclose(cam.R, [[1, 0, 0], [0, -1, 0], [0, 0, -1]], atol=1e-12)
    above = cam.project(np.array([0, 1.0, -5]))  # up in the world is up in the image
    assert above[1] < 239.5


def test_states_round_trip_and_meaning():
    cam = orbit_camera([0, 0.85, 0], 90, 0, 5)
    y = sk.rest_pose()
    y[1] = 0.85
    X = states_from_pose(y[None], cam)[0]
    ends = cam.project(sk.part_endpoints(sk.forward_kinematics(y).points[0]))
    np.testing.assert_allclose(endpoints_from_states(X[None])[0], ends, atol=1e-9)
    # a part parallel to the image plane has foreshortening 1; the torso points up
    assert abs(X[0, 4] - 1) < 0.01
    np.testing.assert_allclose(X[0, 2], -np.pi / 2, atol=1e-6)
    # scale: fy / depth of the part's centre (5 m for the torso seen side-on)
    np.testing.assert_allclose(X[0, 3], 600 / 5, rtol=1e-6)
