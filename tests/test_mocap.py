"""The mocap importer against small clip files written here, and its refusals."""
import json

import numpy as np
import pytest

from stages import mocap
from stages.body import quaternion as quat
from stages.body.skeleton import theta_slice
from stages.errors import InputError

from conftest import clip_rows


def test_import_small_clip(clip_file):
    c = mocap.read_clip(clip_file, action="walking")
    rows = np.array(json.loads(clip_file.read_text())["Frames"])
    assert c.Y.shape == (5, 47) and c.name == "my_walk" and c.split == "train"
    assert c.fps == pytest.approx(30)
    np.testing.assert_allclose(c.Y[:, :3], rows[:, 1:4])
    np.testing.assert_allclose(quat.to_matrix(c.Y[:, 3:7]), quat.to_matrix(rows[:, 4:8]))
    # knee angle (column 20) -> quaternion about z
    np.testing.assert_allclose(c.Y[:, theta_slice("right_knee")],
                               quat.about_z(rows[:, 20]) * np.sign(np.cos(rows[:, 20:21] / 2)))
    # left elbow (column 43)
    ang = 2 * np.arctan2(c.Y[:, theta_slice("left_elbow")][:, 3],
                         c.Y[:, theta_slice("left_elbow")][:, 0])
    np.testing.assert_allclose(ang, rows[:, 43])
    # every quaternion is unit and on the w >= 0 hemisphere
    q = c.Y[:, 3:].reshape(5, 11, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1)
    assert np.all(q[..., 0] >= 0)


def test_split_of_embedded_clips():
    paths = mocap.default_clip_paths()
    for name, (action, split) in mocap.SPLIT.items():
        assert name in paths
    c = mocap.read_clip(paths["walker/turn_left1"], name="walker/turn_left1")
    assert (c.action, c.split) == ("walking", "test")


def _write(tmp_path, obj, text=None):
    p = tmp_path / "bad.txt"
    p.write_text(text if text is not None else json.dumps(obj))
    return p


@pytest.mark.parametrize("make, message", [
    (lambda r: None, "not valid JSON"),
    (lambda r: {"Loop": "wrap"}, "no 'Frames'"),
    (lambda r: {"Frames": []}, "empty"),
    (lambda r: {"Frames": r[:2] + [r[2][:40]]}, "frame 2: row has 40 values, expected 44"),
    (lambda r: {"Frames": r[:3] + [r[3][:10] + ["x"] + r[3][11:]]}, "frame 3: row has non-numeric"),
    (lambda r: {"Frames": [r[0][:5] + [1e400] + r[0][6:]]}, "frame 0: non-finite"),
    (lambda r: {"Frames": r[:1] + [r[1][:8] + [0, 0, 0, 0] + r[1][12:]]},
     "frame 1: zero quaternion for 'chest'"),
])
def test_refusals(tmp_path, make, message):
    rows = clip_rows()
    obj = make(rows)
    p = _write(tmp_path, obj, text="{not json" if obj is None else
               json.dumps(obj).replace("Infinity", "1e400"))
    with pytest.raises(InputError, match=message) as e:
        mocap.read_clip(p)
    assert str(p) in str(e.value)
