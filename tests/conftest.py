import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stages.body.skeleton import rest_pose


def clip_rows(n: int = 5, seed: int = 0) -> list:
    """A small valid DeepMimic clip: rest pose with some joint motion."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        r = [1 / 30, 0.1 * i, 0.85, 0.0]
        for _ in range(3):  # root, chest, neck
            q = np.array([1.0, *rng.normal(0, 0.05, 3)])
            r += list(q / np.linalg.norm(q))
        for side in range(2):
            for kind in ("hip", "knee", "ankle", "shoulder", "elbow"):
                if kind in ("knee", "elbow"):
                    r.append(float(rng.uniform(-0.5, 0)) if kind == "knee"
                             else float(rng.uniform(0, 0.5)))
                else:
                    q = np.array([1.0, *rng.normal(0, 0.1, 3)])
                    r += list(q / np.linalg.norm(q))
        rows.append(r)
    return rows


@pytest.fixture
def clip_file(tmp_path: Path) -> Path:
    p = tmp_path / "my_walk.txt"
    p.write_text(json.dumps({"Loop": "wrap", "Frames": clip_rows()}))
    return p


@pytest.fixture
def rest():
    return rest_pose()


def render_clip(out: Path, clip: str = "walker/turn_left1", fps: float = 4) -> Path:
    """``monopose render --clip CLIP --fps FPS --out OUT`` as a subprocess; the folder."""
    r = subprocess.run([sys.executable, "-m", "monopose_cli", "render", "--clip", clip,
                        "--fps", str(fps), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return out


def rendered_features(clip_name: str, poses, frames, render_config=None, seeds=None):
    """A clip's poses (``poses``: an index of its frames) rendered from 60° azimuth (the
    camera framed on the whole clip), and the Chamfer features of the renders of
    ``frames`` (indices into those poses), frame t's coverage samples drawn with seed t
    (or ``seeds``). Returns the clip, the camera and the features (one per frame)."""
    from stages import chamfer, mocap, render
    from stages.features import compute_features

    clip = mocap.read_clip(mocap.clip_path(clip_name))
    cam = render.default_camera(clip.Y, azimuth=60.0)
    r = render.SequenceRenderer(clip.Y[poses], cam, clip.fps,
                                render_config or render.RenderConfig())
    feats = []
    for t, seed in zip(frames, frames if seeds is None else seeds):
        f = compute_features(r.render(int(t)).image, r.background())
        feats.append(chamfer.chamfer_features(f.fg, f.edges, chamfer.ChamferConfig(),
                                              np.random.default_rng(int(seed))))
    return clip, cam, feats


@pytest.fixture(scope="session")
def rendered():
    """A rendered walking frame: its true pose (47,), camera and Chamfer features."""
    clip, cam, feats = rendered_features("walker/turn_left1", slice(0, 12), [10], seeds=[0])
    return clip.Y[10], cam, feats[0]
