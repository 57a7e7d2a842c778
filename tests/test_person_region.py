"""The person's own foreground (stages.person_region) and its use in the Chamfer maps."""
import numpy as np

from stages import chamfer, person_region
from stages.body.state2d import states_from_pose, endpoints_from_states


def _blob(mask, y0, y1, x0, x1):
    mask[y0:y1, x0:x1] = True
    return mask


def test_components_touching_the_body_are_kept_and_others_dropped():
    # the person (a vertical bar), a passer-by apart from it and a speck of noise:
    # only the person's component survives
    mask = np.zeros((100, 160), bool)
    _blob(mask, 10, 90, 40, 50)          # person
    _blob(mask, 20, 80, 110, 122)        # passer-by
    _blob(mask, 5, 7, 150, 152)          # noise
    axes = np.array([[[[45.0, 15.0], [45.0, 85.0]]]])       # (F=1, P=1, 2, 2)
    core, wide = person_region.body_regions(mask.shape, axes, height=80.0, margin=0.3)
    kept = person_region.person_foreground(mask, core, wide)
    assert kept[10:90, 40:50].all()
    assert not kept[:, 100:].any()
    assert kept.sum() == 80 * 10


def test_a_merged_passer_by_is_cut_at_the_margin():
    # a second silhouette joined to the person's by a bridge: one component, cut to the
    # pixels within margin * height of the person's axes
    mask = np.zeros((100, 200), bool)
    _blob(mask, 10, 90, 40, 50)
    _blob(mask, 48, 52, 50, 150)         # bridge
    _blob(mask, 10, 90, 150, 160)        # the other one
    axes = np.array([[[[45.0, 15.0], [45.0, 85.0]]]])
    core, wide = person_region.body_regions(mask.shape, axes, height=80.0, margin=0.25)
    kept = person_region.person_foreground(mask, core, wide)
    cols = np.flatnonzero(kept.any(axis=0))
    assert kept[10:90, 40:50].all()
    reach = 0.25 * 80 + 0.5 * round(0.1 * 80)       # the margin beyond the drawn axis
    assert 45 + reach - 2 <= cols.max() <= 45 + reach + 2
    assert not kept[:, 150:].any()


def test_core_and_wide_regions_have_their_widths():
    axes = np.array([[[[20.0, 50.0], [180.0, 50.0]]]])      # a horizontal axis
    core, wide = person_region.body_regions((100, 200), axes, height=100.0, margin=0.2)
    core_rows = np.flatnonzero(core[:, 100])
    wide_rows = np.flatnonzero(wide[:, 100])
    assert 9 <= len(core_rows) <= 12                       # 0.1 * height
    assert abs(wide_rows.min() - (50 - 5 - 20)) <= 2 and abs(wide_rows.max() - (50 + 5 + 20)) <= 2


def test_heights_are_floored_for_a_collapsed_frame():
    ends = np.zeros((5, 2, 2, 2))
    ends[:, 0, 1, 1] = 200.0                                # 200 px tall
    ends[2] = 10.0                                          # collapsed: no extent
    h = person_region.person_heights(ends)
    np.testing.assert_allclose(h, [200, 200, 100, 200, 200])


def test_neighbour_frames_stay_in_the_video():
    np.testing.assert_array_equal(person_region.neighbour_frames(0, 10, 2), [0, 1, 2])
    np.testing.assert_array_equal(person_region.neighbour_frames(9, 10, 2), [7, 8, 9])


def test_a_distractor_no_longer_pulls_the_coverage_term(rendered):
    # a rendered frame's foreground with a second person-sized blob beside the person:
    # without the cut the true pose leaves much of the foreground uncovered (the
    # coverage term grows); cut to the person found in 2D (here: the true pose's
    # projection) it reads as without the distractor, and the true pose scores better
    # than the same pose moved toward the distractor
    Y, cam, cf0 = rendered
    from stages import features, render
    from stages.body.skeleton import N_PARTS
    mask = cf0.full("fg_dist", np.inf) == 0
    ys, xs = np.nonzero(mask)
    h = ys.max() - ys.min()
    fg = mask.astype(float)
    x0 = int(xs.max() + 0.8 * h)
    assert x0 + 0.3 * h < fg.shape[1], "the test's frame has no room for the distractor"
    fg[ys.min():ys.max(), x0:x0 + int(0.25 * h)] = 1.0
    edges = np.zeros_like(mask)
    cfg = chamfer.ChamferConfig()
    rng = lambda: np.random.default_rng(0)
    axes = endpoints_from_states(states_from_pose(Y[None], cam))     # (1, 10, 2, 2)
    region = person_region.body_regions(mask.shape, axes, float(h), margin=0.3)
    plain = chamfer.chamfer_features(fg, edges, cfg, rng())
    cut = chamfer.chamfer_features(fg, edges, cfg, rng(), region)
    alone = chamfer.chamfer_features(mask.astype(float), edges, cfg, rng())
    cov = lambda cf, Yq: chamfer.chamfer_costs(Yq[None], cam, cf, cfg)["coverage"][0]
    assert cov(plain, Y) > 3 * cov(alone, Y) + 1.0
    assert abs(cov(cut, Y) - cov(alone, Y)) < 0.5
    assert (cut.full("fg_dist", np.inf) == 0).sum() == mask.sum()
    # the pose moved 0.3 m along the camera's x axis (toward the distractor)
    shifted = Y.copy()
    shifted[:3] += 0.3 * cam.R[0]
    w = lambda cf, Yq: chamfer.weighted_cost(Yq[None], cam, cf, cfg)[0]
    assert w(cut, Y) < w(cut, shifted)


def random_masks(rng: np.random.Generator, n: int, max_side: int, max_box: int,
                 max_r: int):
    """n random (mask, r): up to three boxes (up to max_box px) in an image of up to
    max_side px a side, at the borders and empty ones included, and a radius < max_r."""
    for _ in range(n):
        H, W = rng.integers(3, max_side, 2)
        mask = np.zeros((H, W), bool)
        for _ in range(rng.integers(0, 4)):
            y, x = rng.integers(0, H), rng.integers(0, W)
            mask[y:y + rng.integers(1, max_box), x:x + rng.integers(1, max_box)] = True
        yield mask, int(rng.integers(1, max_r))


def test_dilating_the_bounding_box_only_equals_dilating_the_whole_frame():
    # nothing farther than r from the mask changes, so the cropped dilation must give
    # the whole frame's pixels exactly
    import cv2
    for mask, r in random_masks(np.random.default_rng(0), 200, 120, 25, 50):
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        want = cv2.dilate(mask.astype(np.uint8), kernel) > 0
        np.testing.assert_array_equal(person_region.dilate_disc(mask, r), want)


def test_within_distance_is_the_brute_force_disc_dilation():
    # every pixel against every mask pixel: within r (Euclidean) of one of them
    for mask, r in random_masks(np.random.default_rng(1), 60, 60, 8, 30):
        ys, xs = np.mgrid[:mask.shape[0], :mask.shape[1]]
        my, mx = np.nonzero(mask)
        d2 = (ys[..., None] - my) ** 2 + (xs[..., None] - mx) ** 2
        want = (d2 <= r * r).any(axis=-1) if len(my) else np.zeros(mask.shape, bool)
        np.testing.assert_array_equal(person_region.within_distance(mask, r), want)
