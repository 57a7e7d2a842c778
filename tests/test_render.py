"""monopose render: the sequence folder, its ground truth against the rendered
pixels, self-occlusion, reproducibility, motion helpers and one-line errors."""
import json
import subprocess
import sys
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from monopose_cli.app import app
from stages import mocap, render
from stages.body import quaternion as quat
from stages.body import skeleton as sk
from stages.body.camera import load_camera, orbit_camera
from stages.body.state2d import states_from_pose
from stages.render_person import capsule_entry, cylinder_entry, cylinder_outline

runner = CliRunner()
CLIP = "walker/turn_left1"
M = sk.MARKER_INDEX


def monopose(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "monopose_cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def read_video(path: Path) -> list:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    return frames


def clip_poses(name: str = CLIP) -> mocap.Clip:
    return mocap.read_clip(mocap.clip_path(name), name=name)


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    """The issue's example at the default 640x480, through the CLI."""
    out = tmp_path_factory.mktemp("render") / "turn_left1"
    r = runner.invoke(app, ["render", "--clip", CLIP, "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "38 frames of 640x480" in r.stdout
    with h5py.File(out / "truth.h5") as f:
        truth = {k: f[k][()] for k in f}
        attrs = dict(f.attrs)
        names = json.loads(f["markers"].attrs["names"])
        units = f["markers"].attrs["units"]
    return {"out": out, "truth": truth, "attrs": attrs, "names": names, "units": units,
            "camera": load_camera(out / "camera.json"), "frames": read_video(out / "video.avi"),
            "background": cv2.imread(str(out / "background.png"))}


def silhouette(frame: np.ndarray, background: np.ndarray, threshold: int = 20) -> np.ndarray:
    """Background subtraction: max channel difference, small specks removed."""
    diff = np.abs(frame.astype(int) - background.astype(int)).max(axis=-1) > threshold
    n, lab, stats, _ = cv2.connectedComponentsWithStats(diff.astype(np.uint8), connectivity=8)
    keep = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= 30)
    keep = keep[keep > 0]
    return np.isin(lab, keep)


# ---------------------------------------------------------------------- the folder
def test_sequence_folder_layout(seq):
    out = seq["out"]
    assert sorted(p.name for p in out.iterdir()) == ["background.png", "camera.json",
                                                     "truth.h5", "video.avi"]
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]   # no temp left
    t, T = seq["truth"], 38
    assert t["markers"].shape == (T, 15, 3) and t["markers"].dtype == np.float32
    assert t["markers2d"].shape == (T, 15, 2) and t["markers2d"].dtype == np.float32
    assert t["visible"].shape == (T, 15) and t["visible"].dtype == bool
    assert t["X"].shape == (T, 10, 5) and t["X"].dtype == np.float64
    assert t["view"].shape == (T,) and set(t["view"]) <= set(range(8))
    assert t["pose"].shape == (T, 47) and t["done"].all()
    assert seq["names"] == list(sk.MARKER_NAMES) and seq["units"] == "mm"
    a = seq["attrs"]
    assert a["stage"] == "render" and a["schema_version"] == 1 and a["fps"] == 30.0
    assert json.loads(a["config"])["render"]["seed"] == 0 and a["inputs_hash"]
    # the video reads back with the right count and size, MJPG
    cap = cv2.VideoCapture(str(out / "video.avi"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == T
    fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode()
    cap.release()
    assert fourcc == "MJPG"
    assert len(seq["frames"]) == T and seq["frames"][0].shape == (480, 640, 3)
    assert seq["background"].shape == (480, 640, 3)
    cam = seq["camera"]
    assert (cam.width, cam.height) == (640, 480) and cam.focal == pytest.approx(600)


def test_markers_project_to_markers2d(seq):
    t = seq["truth"]
    uv = seq["camera"].project(t["markers"].astype(float) / 1000.0)
    assert np.max(np.abs(uv - t["markers2d"])) < 0.01
    # and the states X are those of the poses with the written camera
    np.testing.assert_allclose(t["X"], states_from_pose(t["pose"], seq["camera"]), atol=1e-9)


def test_fk_agrees_with_the_importer_on_every_frame(seq):
    clip = clip_poses()
    t = seq["truth"]
    np.testing.assert_array_equal(t["pose"], clip.Y)
    expected = sk.forward_kinematics(clip.Y).markers * 1000.0
    assert np.max(np.abs(t["markers"] - expected)) < 1e-3       # float32 mm


def test_markers_agree_with_pybullet_on_every_frame(seq):
    pybullet = pytest.importorskip("pybullet")
    import pybullet_data
    rows = json.loads(Path(clip_poses().source).read_text())["Frames"]
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        h = pybullet.loadURDF(pybullet_data.getDataPath() + "/humanoid/humanoid.urdf",
                              globalScaling=0.25, physicsClientId=cid)
        idx = {pybullet.getJointInfo(h, i, physicsClientId=cid)[12].decode(): i
               for i in range(pybullet.getNumJoints(h, physicsClientId=cid))}
        markers = seq["truth"]["markers"] / 1000.0
        for t, row in enumerate(rows):
            r = np.array(row)
            pybullet.resetBasePositionAndOrientation(h, r[1:4], [*r[5:8], r[4]],
                                                     physicsClientId=cid)
            for name, (s, w) in mocap.ROW_LAYOUT.items():
                if name in idx:
                    v = r[s:s + w]
                    pybullet.resetJointStateMultiDof(
                        h, idx[name], [v[1], v[2], v[3], v[0]] if w == 4 else [v[0]],
                        physicsClientId=cid)
            got = {"pelvis": np.array(r[1:4])}
            for name in sk.MARKER_NAMES[1:]:
                link = "neck" if name in ("thorax", "head") else name
                st = pybullet.getLinkState(h, idx[link], computeForwardKinematics=True,
                                           physicsClientId=cid)
                pos, rot = np.array(st[4]), quat.to_matrix(np.array([st[5][3], *st[5][:3]]))
                got[name] = pos + rot @ sk.HEAD_CENTRE if name == "head" else pos
            want = np.array([got[n] for n in sk.MARKER_NAMES])
            np.testing.assert_allclose(markers[t], want, atol=2e-5, err_msg=f"frame {t}")
    finally:
        pybullet.disconnect(cid)


# ---------------------------------------------------------------------- pixels vs truth
def test_visible_markers_lie_in_the_silhouette(seq):
    """Background subtraction on the written video: every visible marker is on the
    person's silhouette, within 2 px (wrists, ankles and shoulders sit on the flat
    end caps of their cylinders, i.e. on the silhouette's edge)."""
    t = seq["truth"]
    checked = 0
    for i, frame in enumerate(seq["frames"]):
        near = cv2.dilate(silhouette(frame, seq["background"]).astype(np.uint8),
                          np.ones((5, 5), np.uint8)) > 0
        for m in np.flatnonzero(t["visible"][i]):
            u, v = np.round(t["markers2d"][i, m]).astype(int)
            assert near[v, u], f"frame {i}: visible {sk.MARKER_NAMES[m]} off the silhouette"
            checked += 1
    assert checked > 0.8 * t["visible"].size


def test_silhouette_box_matches_the_projected_cylinders(seq):
    t, cam = seq["truth"], seq["camera"]
    outline = cylinder_outline(sk.part_endpoints(sk.forward_kinematics(t["pose"]).points),
                               n=360)
    uv = cam.project(outline.reshape(len(t["pose"]), -1, 3))
    for i, frame in enumerate(seq["frames"]):
        ys, xs = np.nonzero(silhouette(frame, seq["background"]))
        got = np.array([xs.min(), xs.max(), ys.min(), ys.max()])
        want = np.array([uv[i, :, 0].min(), uv[i, :, 0].max(), uv[i, :, 1].min(),
                         uv[i, :, 1].max()])
        assert np.all(np.abs(got - want) <= 3.0), (i, got, want)
        # nothing but the person differs from the background
        assert 120 <= got[3] - got[2] <= 260


def test_silhouette_matches_the_renderers_person_mask():
    clip = clip_poses()
    Y = clip.Y[::6]
    cam = render.default_camera(Y, azimuth=120, width=320, height=240)
    r = render.SequenceRenderer(Y, cam, clip.fps, render.RenderConfig(seed=3))
    bg = r.background()
    for i in range(len(Y)):
        f = r.render(i)
        mask, sil = f.person_mask(), silhouette(f.image, bg)
        iou = (mask & sil).sum() / (mask | sil).sum()
        assert iou > 0.85, (i, iou)


def test_lens_distortion_is_rendered_as_projected():
    """With a distorted camera the rays of the pixels are undistorted: visible
    markers, projected with distortion, land on the rendered person."""
    from stages.body.camera import camera_from_dict
    clip = clip_poses()
    Y = clip.Y[::6]
    data = render.default_camera(Y, azimuth=200, distance=3.5, width=320, height=240).to_json()
    data["dist"] = [-0.25, 0.08, 0.001, -0.001, 0.0]
    cam = camera_from_dict(data)
    r = render.SequenceRenderer(Y, cam, 5.0, render.RenderConfig(clutter=False))
    truth = render.ground_truth(Y, cam)
    for i in range(len(Y)):
        mask = cv2.dilate(r.render(i).person_mask().astype(np.uint8), np.ones((3, 3), np.uint8))
        for m in np.flatnonzero(truth.visible[i]):
            u, v = np.round(truth.markers2d[i, m]).astype(int)
            assert mask[v, u], (i, sk.MARKER_NAMES[m])


def test_marker_behind_the_torso_in_a_side_view_is_not_visible():
    """Rest pose, left arm raised forward; the camera on the person's left: the
    right elbow is behind the torso."""
    y = sk.rest_pose()
    y[sk.theta_slice("left_shoulder")] = quat.about_z(np.pi / 2)
    Y = y[None]
    side = orbit_camera(np.zeros(3), 90, 10, 4, 320, 240, 300)     # on the -z (left) side
    front = orbit_camera(np.zeros(3), 0, 10, 4, 320, 240, 300)
    vis_side = render.ground_truth(Y, side).visible[0]
    vis_front = render.ground_truth(Y, front).visible[0]
    assert not vis_side[M["right_elbow"]]
    assert vis_side[M["left_elbow"]] and vis_side[M["left_wrist"]]
    assert vis_front[M["right_elbow"]] and vis_front[M["left_elbow"]]
    # the z-buffer agrees: the torso is what the camera sees at the right elbow
    r = render.SequenceRenderer(Y, side, 30.0, render.RenderConfig(noise_sigma=0))
    part = r.person(0).full_part_map(240, 320)
    u, v = np.round(side.project(sk.forward_kinematics(Y).markers[0, M["right_elbow"]]))
    assert sk.PART_NAMES[part[int(v), int(u)]] == "torso"


@pytest.mark.parametrize("name, azimuth", [(CLIP, 90), ("humanoid3d_dance_b", 0)])
def test_visibility_agrees_with_the_zbuffer(name, azimuth):
    """The exact-ray visibility against the rasterised part map: a visible marker
    has one of its own parts within a pixel, a hidden one another part."""
    clip = clip_poses(name)
    Y = clip.Y[::4]
    cam = render.default_camera(Y, azimuth=azimuth, width=320, height=240)
    r = render.SequenceRenderer(Y, cam, clip.fps, render.RenderConfig(clutter=False))
    truth = render.ground_truth(Y, cam)
    own = render.own_parts(sk.forward_kinematics(Y).points)
    exact, hidden = [], 0
    for i in range(len(Y)):
        part = r.person(i).full_part_map(240, 320)
        for m in range(15):
            u, v = np.round(truth.markers2d[i, m]).astype(int)
            near = part[max(v - 1, 0):v + 2, max(u - 1, 0):u + 2].ravel()
            near = near[near >= 0]
            if truth.visible[i, m]:
                assert own[i, m, near].any(), (i, sk.MARKER_NAMES[m])
                exact.append(part[v, u] >= 0 and own[i, m, part[v, u]])
            else:
                hidden += 1
                assert (~own[i, m, near]).any(), (i, sk.MARKER_NAMES[m])
    assert hidden > 0 and np.mean(exact) > 0.9


def test_cylinder_entry_against_ray_marching():
    rng = np.random.default_rng(0)
    steps = np.arange(0.5, 6.0, 1e-4)
    hits = 0
    for trial in range(150):
        A = rng.normal(0, 0.3, 3) + [0, 0, 3]
        B = A + rng.normal(0, 0.3, 3)
        r0, r1 = rng.uniform(0.03, 0.15, 2)
        aim = (A + B) / 2 + rng.normal(0, 0.05 if trial % 2 else 0.3, 3)
        d = aim / aim[2]
        L = np.linalg.norm(B - A)
        w = (B - A) / L
        rel = steps[:, None] * d - A
        s = rel @ w
        inside = (s >= 0) & (s <= L) & \
            (np.linalg.norm(rel - s[:, None] * w, axis=1) <= r0 + (r1 - r0) * s / L)
        t, kind = cylinder_entry(d, A, B, np.float64(r0), np.float64(r1))
        if inside.any():
            hits += 1
            assert abs(t - steps[np.argmax(inside)]) < 2e-4 and kind >= 0
        else:
            assert np.isinf(t) and kind == -1
    assert hits > 50


def test_capsule_entry_against_ray_marching():
    # the capsule: points within r(s) of the axis segment's nearest point, or within the
    # end spheres (A, r0), (B, r1)
    rng = np.random.default_rng(1)
    steps = np.arange(0.5, 6.0, 1e-4)
    hits = sphere_hits = 0
    for trial in range(150):
        A = rng.normal(0, 0.3, 3) + [0, 0, 3]
        B = A + rng.normal(0, 0.3, 3)
        r0, r1 = rng.uniform(0.03, 0.15, 2)
        L = np.linalg.norm(B - A)
        w = (B - A) / L
        # aim near the middle, or beyond an end cap, where only the end sphere is hit
        u = rng.uniform(0.4, 0.8)
        beyond = A - u * r0 * w if trial % 2 else B + u * r1 * w
        aim = beyond if trial % 3 else (A + B) / 2 + rng.normal(0, 0.05, 3)
        d = aim / aim[2]
        rel = steps[:, None] * d - A
        s = rel @ w
        in_cyl = (s >= 0) & (s <= L) & \
            (np.linalg.norm(rel - s[:, None] * w, axis=1) <= r0 + (r1 - r0) * s / L)
        in_a = np.linalg.norm(rel, axis=1) <= r0
        in_b = np.linalg.norm(steps[:, None] * d - B, axis=1) <= r1
        inside = in_cyl | in_a | in_b
        t, kind = capsule_entry(d, A, B, np.float64(r0), np.float64(r1))
        if inside.any():
            hits += 1
            first = np.argmax(inside)
            assert abs(t - steps[first]) < 2e-4 and kind >= 0
            sphere_hits += not in_cyl[first]
        else:
            assert np.isinf(t) and kind == -1
    assert hits > 50 and sphere_hits > 20, (hits, sphere_hits)


def test_capsules_girth_and_shadow():
    # capsules cover the cylinders and more; a greater girth more still; the shadow
    # darkens floor pixels near the feet only, and not the background plate
    clip = clip_poses()
    Y = clip.Y[:1]
    cam = render.default_camera(clip.Y, width=320, height=240)
    base = dict(noise_sigma=0, blur_sigma=0)
    masks = {}
    for name, cfg in (("cyl", {}), ("caps", {"body": "capsules"}),
                      ("thick", {"body": "capsules", "girth": 1.3})):
        masks[name] = render.SequenceRenderer(Y, cam, clip.fps, render.RenderConfig(
            **base, **cfg)).render(0).person_mask()
    assert np.all(masks["caps"] >= masks["cyl"]) and masks["caps"].sum() > masks["cyl"].sum()
    assert np.all(masks["thick"] >= masks["caps"])
    assert masks["thick"].sum() > 1.15 * masks["caps"].sum()
    plain = render.SequenceRenderer(Y, cam, clip.fps, render.RenderConfig(**base))
    shaded = render.SequenceRenderer(Y, cam, clip.fps, render.RenderConfig(**base, shadow=0.6))
    assert np.array_equal(plain.background(), shaded.background())
    a, b = plain.render(0), shaded.render(0)
    darker = (a.image.astype(int) - b.image.astype(int)).max(axis=-1) > 10
    assert darker.sum() > 30
    assert not (darker & a.person_mask()).any()
    assert np.all(shaded.floor[darker]) and plain.floor is None
    # near the feet: within a body height's image span below-ish the person
    ys, xs = np.nonzero(a.person_mask())
    dy, dx = np.nonzero(darker)
    assert dy.min() > ys.min() + 0.5 * (ys.max() - ys.min())
    assert dx.min() > xs.min() - (ys.max() - ys.min()) and dx.max() < xs.max() + (ys.max() - ys.min())


# ---------------------------------------------------------------------- reproducible
def test_same_seed_same_video(tmp_path):
    args = ["render", "--clip", CLIP, "--size", "160x120", "--fps", "10", "--distractors",
            "--illumination"]
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        r = runner.invoke(app, args + ["--seed", str(seed), "--out", str(tmp_path / name)])
        assert r.exit_code == 0, r.output
    a, b, c = (read_video(tmp_path / n / "video.avi") for n in "abc")
    assert len(a) == len(b) == 13
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    video = lambda n: (tmp_path / n / "video.avi").read_bytes()
    assert video("a") == video("b")                 # byte for byte, even the file
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))
    # in memory too, and independent of the order frames are rendered in
    clip = clip_poses()
    cam = render.default_camera(clip.Y, width=96, height=72)
    cfg = render.RenderConfig(seed=2, distractors=True, illumination=True)
    r1, r2 = (render.SequenceRenderer(clip.Y[:4], cam, 30.0, cfg) for _ in range(2))
    first = [r1.render(i).image for i in range(4)]
    backwards = [r2.render(i).image for i in reversed(range(4))][::-1]
    assert all(np.array_equal(x, y) for x, y in zip(first, backwards))


def test_distractors_and_illumination_change_the_scene():
    clip = clip_poses()
    Y = clip.Y
    cam = render.default_camera(Y, width=160, height=120)
    plain = render.SequenceRenderer(Y, cam, clip.fps, render.RenderConfig(noise_sigma=0))
    moving = render.SequenceRenderer(Y, cam, clip.fps,
                                     render.RenderConfig(noise_sigma=0, distractors=True))
    lit = render.SequenceRenderer(Y, cam, clip.fps,
                                  render.RenderConfig(noise_sigma=0, illumination=True))
    bg = plain.background().astype(int)
    for i in (0, 20):
        f = plain.render(i)
        off = cv2.dilate(f.person_mask().astype(np.uint8), np.ones((3, 3), np.uint8)) == 0
        assert np.abs(f.image.astype(int) - bg).max(axis=-1)[off].max() <= 2
        g = moving.render(i)
        assert (np.abs(g.image.astype(int) - bg).max(axis=-1)[off] > 40).sum() > 20
    means = [lit.render(i).image.mean() for i in range(0, len(Y), 6)]
    assert max(means) - min(means) > 5


# ---------------------------------------------------------------------- motion, camera
def test_loops_continue_the_root_motion():
    Y = clip_poses().Y
    L = render.loop_clip(Y, 3)
    T = len(Y)
    assert L.shape == (3 * T, 47)
    np.testing.assert_array_equal(L[:T], Y)
    np.testing.assert_allclose(L[T:2 * T, 7:], Y[:, 7:], atol=1e-12)   # joints repeat
    # the seam moves the root like the last step of the clip
    step = lambda a, b: np.linalg.norm(a[[0, 2]] - b[[0, 2]])
    assert step(L[T], L[T - 1]) == pytest.approx(step(Y[-1], Y[-2]), rel=1e-6)
    assert np.all(np.abs(np.diff(L[:, 1])) < 0.05)                     # height continuous
    psi = np.unwrap(render.heading(L))
    assert np.all(np.abs(np.diff(psi)) < 0.2)                         # yaw continuous
    turn = psi[T - 1] - psi[0]
    assert psi[3 * T - 1] - psi[0] == pytest.approx(3 * turn + 2 * (psi[T - 1] - psi[T - 2]),
                                                    abs=1e-6)
    # a cycle's body shape is a rigid ground motion of the first one's
    m0 = sk.forward_kinematics(Y).markers
    m1 = sk.forward_kinematics(L[T:2 * T]).markers
    d0 = np.linalg.norm(m0[:, 1:] - m0[:, :1], axis=-1)
    d1 = np.linalg.norm(m1[:, 1:] - m1[:, :1], axis=-1)
    np.testing.assert_allclose(d0, d1, atol=1e-9)
    assert np.allclose(render.loop_clip(Y, 1), Y)


def test_resample_fps_with_slerp():
    Y = clip_poses().Y
    R = render.resample(Y, 30.0, 60.0)
    assert len(R) == 2 * len(Y) - 1
    np.testing.assert_allclose(R[::2], np.concatenate([Y[:, :3], quat.align_signs(
        Y[:, 3:].reshape(len(Y), 11, 4)).reshape(len(Y), 44)], axis=1), atol=1e-9)
    np.testing.assert_allclose(R[1, :3], 0.5 * (Y[0, :3] + Y[1, :3]))
    mid = quat.slerp(np.array([0.0, 1.0]), Y[:2, 3:7], np.array([0.5]))
    np.testing.assert_allclose(quat.to_matrix(R[1, 3:7]), quat.to_matrix(mid[0]), atol=1e-9)
    assert len(render.resample(Y, 30.0, 10.0)) == 13


def test_view_index_by_hand():
    y = sk.rest_pose()[None]                 # faces +x
    for azimuth, view in ((0, 0), (90, 6), (180, 4), (270, 2), (45, 7), (-45, 1)):
        cam = orbit_camera(np.zeros(3), azimuth, 10, 5)
        assert render.view_indices(y, cam)[0] == view, azimuth
    # turning the body +90 deg about +Y with the camera on +x: facing -z -> view 2
    y2 = y.copy()
    y2[0, 3:7] = [np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0]
    assert render.view_indices(y2, orbit_camera(np.zeros(3), 0, 10, 5))[0] == 2


def test_default_camera_is_placed_from_the_walking_direction():
    Y = clip_poses("walker/0walk_forward").Y
    yaw = render.walking_yaw(Y)
    assert abs(yaw) < 0.1                     # walks along +x
    front = render.default_camera(Y, azimuth=0)
    c = front.centre - Y[:, :3].mean(0)
    assert c[0] > 4.5 and abs(c[2]) < 0.5 and c[1] == pytest.approx(5 * np.sin(np.radians(10)))
    assert np.bincount(render.view_indices(Y, front)).argmax() == 0
    left = render.default_camera(Y, azimuth=90)
    assert np.bincount(render.view_indices(Y, left)).argmax() == 6
    fr = render.framing(sk.forward_kinematics(Y).points, front)
    assert fr.all_in_view.all()
    # a person ~200 px tall at 5 m
    m2 = front.project(sk.forward_kinematics(Y).points)
    assert 170 < np.median(m2[..., 1].max(1) - m2[..., 1].min(1)) < 230


# ---------------------------------------------------------------------- CLI behaviour
def test_rerender_replaces_a_sequence_but_not_other_folders(tmp_path):
    out = tmp_path / "seq"
    base = ["render", "--clip", CLIP, "--size", "96x72", "--fps", "5", "--out", str(out)]
    assert runner.invoke(app, base + ["--seed", "1"]).exit_code == 0
    first = (out / "video.avi").read_bytes()
    assert runner.invoke(app, base + ["--seed", "2"]).exit_code == 0
    assert (out / "video.avi").read_bytes() != first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    r = monopose("render", "--clip", CLIP, "--size", "96x72", "--out", other)
    assert r.returncode != 0 and "not a sequence folder" in r.stderr
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]


def test_partly_outside_the_image_warns(tmp_path):
    r = monopose("render", "--clip", CLIP, "--size", "96x72", "--fps", "5", "--distance",
                 "1.5", "--out", tmp_path / "close")
    assert r.returncode == 0, r.stderr
    assert "partly outside the image" in r.stderr and "Traceback" not in r.stderr
    assert (tmp_path / "close" / "truth.h5").is_file()


def _camera_file(path: Path, **change) -> Path:
    cam = orbit_camera(np.array([0.5, 0.9, -0.2]), 30, 10, 5)
    data = cam.to_json()
    data.update(change)
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("args, message", [
    (["--clip", "walker/no_such_clip"], "--clip: unknown clip 'walker/no_such_clip'"),
    (["--clip", CLIP, "--camera", "{skew}"], "camera 'R' is not a rotation"),
    (["--clip", CLIP, "--camera", "{away}"], "the camera sees no part of the person"),
    (["--clip", CLIP, "--camera", "{missing}"], "camera file not found"),
    (["--clip", CLIP, "--camera", "{good}", "--azimuth", "30"],
     "--azimuth: not allowed with --camera"),
    (["--clip", CLIP, "--shirt", "300,0,0"], "--shirt: expected R,G,B"),
    (["--clip", CLIP, "--size", "big"], "--size: expected WIDTHxHEIGHT"),
    (["--clip", CLIP, "--distance", "0"], "--distance: must be between"),
    (["--clip", CLIP, "--loops", "0"], "--loops: must be a positive integer"),
    (["--clip", CLIP, "--noise-sigma", "-1"], "--noise-sigma: must be in [0, 50]"),
    (["--clip", CLIP, "--body", "boxes"], "--body: must be one of cylinders, capsules"),
    (["--clip", CLIP, "--girth", "3"], "--girth: must be in [0.5, 2]"),
    (["--clip", CLIP, "--shadow", "-0.1"], "--shadow: must be in [0, 1]"),
])
def test_bad_arguments_are_one_line_errors(tmp_path, args, message):
    cams = {"{skew}": _camera_file(tmp_path / "skew.json",
                                   R=[[1, 0, 0], [0, 1, 0.1], [0, 0, 1]]),
            "{away}": _camera_file(tmp_path / "away.json", t=[0, 0, -50.0]),
            "{missing}": tmp_path / "nope.json",
            "{good}": _camera_file(tmp_path / "good.json")}
    out = tmp_path / "data" / "seq"
    r = monopose("render", *[cams.get(a, a) for a in args], "--out", out, cwd=tmp_path)
    assert r.returncode != 0
    assert message in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "data").exists()


def test_help():
    r = runner.invoke(app, ["render", "--help"])
    assert r.exit_code == 0 and "--azimuth" in r.output and "--loops" in r.output
