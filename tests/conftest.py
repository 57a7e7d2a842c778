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


@pytest.fixture(scope="session")
def rendered():
    """A rendered walking frame: its true pose (47,), camera and Chamfer features."""
    from stages import chamfer, mocap, render
    from stages.features import compute_features

    clip = mocap.read_clip(mocap.clip_path("walker/turn_left1"))
    Y = clip.Y[:12]
    cam = render.default_camera(clip.Y, azimuth=60.0)
    r = render.SequenceRenderer(Y, cam, clip.fps)
    frame = r.render(10).image
    feats = compute_features(frame, r.background())
    cf = chamfer.chamfer_features(feats.fg, feats.edges, chamfer.ChamferConfig(),
                                  np.random.default_rng(0))
    return Y[10], cam, cf
