"""The person's width measured in the image (stages.body_width)."""
import numpy as np
import pytest

from conftest import rendered_features
from stages import body_width, chamfer, render


def test_parabola_minimum_of_a_quadratic_is_exact():
    grid = np.arange(0.7, 1.6001, 0.025)
    assert body_width.parabola_minimum((grid - 1.137) ** 2, grid) == pytest.approx(1.137)
    assert body_width.parabola_minimum(3 * (grid - 0.81) ** 2 + 2, grid) == pytest.approx(0.81)


def test_parabola_minimum_at_the_grid_ends():
    grid = np.linspace(0.7, 1.6, 10)
    assert body_width.parabola_minimum(grid, grid) == pytest.approx(0.7)      # rising
    assert body_width.parabola_minimum(-grid, grid) == pytest.approx(1.6)     # falling


def _frames(girth: float, body: str = "cylinders", n: int = 3):
    """n rendered frames of a walk by a body ``girth`` times the model's width: their
    true poses (n, 47), camera and Chamfer features."""
    poses = np.arange(0, 40, 40 // n)[:n]
    clip, cam, feats = rendered_features("walker/turn_left0", poses, range(n),
                                         render.RenderConfig(girth=girth, body=body))
    return clip.Y[poses], cam, feats


@pytest.mark.parametrize("girth", [0.85, 1.0, 1.25])
def test_the_rendered_width_is_recovered_at_the_true_poses(girth):
    Y, cam, feats = _frames(girth)
    rho, cost = body_width.estimate_radius_scale(Y, cam, feats, chamfer.ChamferConfig())
    assert cost.shape == body_width.SCALES.shape
    # the renderer's filled polygons reach ~half a pixel beyond the true outline,
    # which reads as a few per cent of a limb's radius
    assert girth * 0.98 < rho < girth * 1.07


def test_a_wider_body_measures_wider_in_the_same_poses():
    Y, cam, narrow = _frames(1.0, "capsules")
    _, _, wide = _frames(1.2, "capsules")
    config = chamfer.ChamferConfig()
    r1, _ = body_width.estimate_radius_scale(Y, cam, narrow, config)
    r2, _ = body_width.estimate_radius_scale(Y, cam, wide, config)
    assert r2 / r1 == pytest.approx(1.2, abs=0.05)


def test_edge_costs_vectorised_match_one_scale_at_a_time():
    Y, cam, feats = _frames(1.1, n=2)
    config = chamfer.ChamferConfig()
    scales = np.array([0.9, 1.1, 1.3])
    costs = body_width.edge_costs(Y, cam, feats, config, scales)
    for t in range(2):
        for i, s in enumerate(scales):
            one = chamfer.chamfer_costs(Y[t][None], cam, feats[t],
                                        chamfer.ChamferConfig(radius_scale=s))["edge"][0]
            assert costs[t, i] == pytest.approx(one, abs=1e-3)


def test_no_frames_keep_the_configured_scale():
    rho, cost = body_width.estimate_radius_scale(np.zeros((0, 47)), None, [],
                                                 chamfer.ChamferConfig(radius_scale=1.3))
    assert rho == 1.3 and np.isnan(cost).all()


def test_a_broad_body_fitted_with_its_measured_width_stays_at_its_depth():
    # a body 25% broader than the model, fitted to its image from its true pose with
    # a free root: with the model's radii the fit pulls it toward the camera (wider
    # parts explained by nearer ones); with the measured radius scale it stays
    from stages import fit2d
    Y, cam, feats = _frames(1.25, n=3)
    config = chamfer.ChamferConfig()
    rho, _ = body_width.estimate_radius_scale(Y, cam, feats, config)

    def depth_change(radius_scale):
        cfg = chamfer.ChamferConfig(radius_scale=radius_scale)
        Y1 = np.stack([fit2d.refine_to_image(Y[t][None], cam, feats[t], cfg, 1.0, 10,
                                             fit2d.prior_sigmas(3.0))[0] for t in range(3)])
        z = lambda A: cam.to_camera(A[:, :3])[:, 2]
        return float(np.mean(z(Y1) - z(Y)))

    model, measured = depth_change(1.0), depth_change(rho)
    assert model < -0.05, model                   # >5 cm nearer with the model's radii
    assert abs(measured) < 0.3 * abs(model), (model, measured)
