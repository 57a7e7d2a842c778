"""Finding the person in 2D: PAMPAS on the view-based loose-limbed model (§4.3)
with the occlusion-sensitive likelihood (§4.2).

For each candidate view V the graph of Fig. 3(b) is solved with :func:`stages.nbp.pampas`:
kinematic edges carry the learned conditionals psi^K(X_j | X_i, V); occlusion edges
enter through the likelihood: the hidden binary occlusion variables of a part's
pixels are marginalised by Monte Carlo, pairing every candidate state of part i
with a state drawn from the current belief of each part that can occlude it
(parts in front of it in V's depth order), whose pixels then carry no evidence
about part i. The view posterior p(V | I) ∝ p(V) exp(score_V), with score_V the
log joint probability of the view's most likely configuration.

The most likely pose of a solved view is not each belief's best particle on its own
(those need not fit together) but the joint MAP over the parts' belief particles and
bottom-up proposals: exact max-product on the kinematic tree (:func:`joint_map`).
Each solved view and its mirror interpretation are then polished and rescored with
the whole-body silhouette likelihood of :mod:`stages.union2d` (every pixel counted
once, however many parts cover it): the per-part likelihoods let two parts claim the
same limb, and the configurations PAMPAS returns are not the best ones under its own
model. The polish first moves whole limbs among the same candidates to silhouette no
part explains yet (:func:`stages.union2d.union_block_search`: single limbs, both limbs
of a pair together, and again from other torso candidates), then climbs locally; the
mirror interpretation is the polished configuration with left and right exchanged.
The view sequence is chosen by Viterbi over these scores (:func:`choose_views`).

The part likelihood may carry a per-part colour term (a Lab Gaussian per part against
the whole person's, :class:`stages.proposals.ColourModel`), combined with the
silhouette by independence (§4.2); ``monopose nbp2d`` learns it from a silhouette-only
first pass over a few frames of the video (``colour_weight``, ``colour_frames``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import ClassVar

import numpy as np
from scipy.ndimage import gaussian_filter1d, median_filter
from scipy.special import logsumexp

from . import nbp, union2d
from .body.skeleton import MARKER_INDEX, MARKER_MIRROR, N_PARTS, PART_AXES, PART_MIRROR
from .body.state2d import markers2d_from_states, part_corners
from .chamfer import distance_to, person_edges
from .limbs2d import KINEMATIC_EDGES, N_VIEWS, LimbModel, mirror_view, wrap_angle
from .proposals import inside_trapezoids, part_log_likelihood


@dataclass(frozen=True)
class Nbp2dConfig:
    """PAMPAS settings (the paper: 100 particles, 800-component messages, 5 iterations)."""

    n_particles: int = 100
    n_iter: int = 5
    views: int = 2                 # views solved in full (the most promising first)
    screen: str = "tree"           # how every view is screened: "tree" (joint MAP over
                                   # the proposals) or "pampas" (a short, small run of
    screen_particles: int = 60     # this many particles
    screen_iter: int = 3           # and iterations)
    bandwidth: tuple = (3.0, 3.0, 0.08, 0.03, 0.05)   # proposal kernel (u, v, phi, rel s, f)
    proposal_floor: float = -4.0   # log weight floor of weak proposals (relative to best)
    effective_points: float = 15.0 # independent observations per part in phi(I | X_i)
    view_switch_cost: float = 20.0 # per 45° bin between consecutive frames (Viterbi)
    motion_px: float = 8.0         # typical motion of a part's centre between frames
    union_weight: float = 2.0      # > 0: candidates scored by union2d's whole-body
                                   # silhouette likelihood (this weight) + conditionals
    refine_sweeps: int = 12        # and first climbed by union2d.refine_configuration
    union_block_sweeps: int = 3    # > 0: before that, at most this many sweeps of block
                                   # ascent of that score over the candidates, from the
                                   # joint MAP (union2d.union_block_map)
    union_pair_blocks: bool = True # the block ascent also moves both arms / both legs
                                   # together (union2d._best_limb_pair)
    torso_starts: int = 3          # and starts again from this many other distinct torso
                                   # candidates (union2d.union_block_search)
    joint_map: bool = True         # candidates: the joint MAP over belief particles and
                                   # proposals (else each belief's best particle)
    joint_samples: int = 9         # whole 2D poses drawn per candidate from that tree
                                   # distribution (predict-moe's 2D inputs; 0: none)
    colour_weight: float = 0.5     # the per-part colour term of phi(I | X_i) (§4.2), learned
                                   # from a silhouette-only first pass (0: silhouette only)
    colour_frames: int = 8         # frames of that first pass, spread over the video
    heading_speed: float = 0.9     # the view sequence's facing-follows-motion prior
    heading_sigma: float = 0.5     # (heading_log_prior): forward speed and spread (m/s)
                                   # of a walker's feet on the ground (0 speed: off)
    edge_weight: float = 100.0     # the view sequence's occlusion edges: each candidate's
                                   # visible outline points' mean distance (px) to image
                                   # edges (occlusion_edge_px) times this is taken off
                                   # its score (0: off; chosen on the walking train
                                   # renders, dancing.toml turns it off)
    edge_band_px: int = 3          # the image edges within this distance of the foreground
    label_sigma_px: float = 10.0   # a labelled frame's markers (--labels): each
                                   # candidate's markers scored against them by a
                                   # Gaussian of this spread (px; label_log_prior)
    limb_identity: bool = True     # after the view sequence, the arms' and the legs' left
                                   # and right kept apart over time (limb_exchanges; 10
                                   # walking train renders: 79.3 -> 52.8 px summed;
                                   # dancing.toml turns it off)
    identity_motion_px: float = 10.0  # a marker's typical motion between frames there
    identity_edge_weight: float = 20.0  # the image edges' say in it (exchange_edge_gain;
                                   # 10 walking train renders, the pass's 2D summed: 52.8
                                   # px at 0, 52.2 at 10, 50.7 at 20 and 30, 55.8 at 50)
    identity_cost: float = 0.5     # and the cost (log units) of each frame whose pair
                                   # is read the other way than the 2D stage read it
                                   # (5 of those renders: 24.5 px summed, 23.9-26.5
                                   # for costs 0.05-2 at 10 px, 32.3 without)
    seed: int = 0

    #: The settings that only the choice of the view sequence reads (choose_views and
    #: its heading prior), not the per-frame inference (infer_frame).
    SEQUENCE_SETTINGS: ClassVar[tuple] = ("view_switch_cost", "motion_px", "heading_speed",
                                          "heading_sigma", "label_sigma_px", "edge_weight",
                                          "limb_identity", "identity_motion_px",
                                          "identity_cost", "identity_edge_weight")

    def per_frame_settings(self) -> dict:
        """The settings :func:`infer_frame` reads: the key of per-frame results, which
        other sequence settings leave valid."""
        return {k: v for k, v in asdict(self).items() if k not in self.SEQUENCE_SETTINGS}


@dataclass
class FrameResult:
    """One frame's inference for its ``k`` most promising views.

    Attributes
    ----------
    views : ndarray of shape (k,)            the candidate views, best score first
    scores : ndarray of shape (k,)           their joint scores (log p of the MAP)
    states : ndarray of shape (k, 10, N, 5)  belief particles per view and part
    weights : ndarray of shape (k, 10, N)    their normalised weights
    map_states : ndarray of shape (k, 10, 5) the most likely configuration (refined)
    view_posterior : ndarray of shape (8,)   p(V | I) of this frame alone
    joint : ndarray of shape (k, S, 10, 5)   whole poses drawn per candidate
                                             (:func:`joint_samples`; S may be 0)
    edge_px : ndarray of shape (k,)          each candidate's occlusion edges
                                             (:func:`occlusion_edge_px`), for the view
                                             sequence
    """

    views: np.ndarray
    scores: np.ndarray
    states: np.ndarray
    weights: np.ndarray
    map_states: np.ndarray
    view_posterior: np.ndarray
    joint: np.ndarray
    edge_px: np.ndarray

    @property
    def markers2d(self) -> np.ndarray:
        """The 15 markers (15, 2) of the best view's most likely pose."""
        return markers2d_from_states(self.map_states[0])


def make_proposals(states: np.ndarray, scores: np.ndarray, config: Nbp2dConfig) -> list:
    """Kernel-density proposal distributions from the bottom-up proposals (10, K, 5)."""
    out = []
    for p in range(N_PARTS):
        s = scores[p] - np.max(scores[p])
        s = np.maximum(s, config.proposal_floor)
        bw = np.array(config.bandwidth, float)
        bw[3] = bw[3] * np.median(states[p, :, 3])          # relative scale bandwidth
        out.append(nbp.Proposal(states[p], s, bw))
    return out


def _graph(model: LimbModel, view: int) -> nbp.Graph:
    edges = {}
    for a, b in KINEMATIC_EDGES:
        edges[(a, b)] = model.conditional(view, a, b)
        edges[(b, a)] = model.conditional(view, b, a)
    return nbp.Graph(N_PARTS, edges)


def _likelihood(features, model: LimbModel, view: int, colour_model, rng,
                effective_points: float | None = None):
    """log phi(I | X_i) with occlusion by the parts in front: by draws from their
    current beliefs (a list of nbp.Particles), or by their states in one configuration
    (an array (10, 5)); no occlusion with None."""
    def loglik(part: int, X: np.ndarray, beliefs) -> np.ndarray:
        X = _clip_states(X)
        occ = model.occluders(view, part) if beliefs is not None else []
        if not occ:
            return part_log_likelihood(features, X, part, colour_model=colour_model,
                                       effective_points=effective_points)
        if isinstance(beliefs, np.ndarray):      # one configuration (10, 5): its own parts
            return part_log_likelihood(features, X, part, beliefs[occ], occ, colour_model,
                                       effective_points)
        draws = np.stack([beliefs[o].x[rng.choice(len(beliefs[o].x), size=len(X),
                                                  p=beliefs[o].weights)] for o in occ], 1)
        return part_log_likelihood(features, X, part, draws, occ, colour_model,
                                   effective_points)
    return loglik


def joint_score(model: LimbModel, view: int, X: np.ndarray, loglik) -> float:
    """log of the unnormalised joint p(X | I, V) of one configuration X (10, 5):
    sum of the occlusion-sensitive log phi (§4.2: each part's pixels inside the parts
    in front of it in V's depth order carry no evidence about it) and the log
    kinematic conditionals (parent to child)."""
    s = sum(float(loglik(p, X[p:p + 1], X)[0]) for p in range(N_PARTS))
    return s + union2d.kinematic_score(model, view, X)


def _solve_view(features, proposals, model, view, colour_model, n_particles, n_iter, rng,
                effective_points=None):
    loglik = _likelihood(features, model, view, colour_model, rng, effective_points)
    res = nbp.pampas(_graph(model, view), proposals, loglik, n_particles, n_iter, rng)
    X = np.stack([b.best() for b in res.beliefs])
    X[:, 2] = wrap_angle(X[:, 2])
    return res, X, joint_score(model, view, X, loglik)


def joint_map(model: LimbModel, view: int, candidates: list, log_phi: list,
              pairwise: dict | None = None) -> tuple[np.ndarray, float]:
    """The most likely whole configuration among discrete candidate states of the parts.

    Exact max-product on the kinematic tree (:func:`stages.nbp.tree_max_product`) of

        sum_i log phi(I | X_i) + sum_(i,j) log psi^K_ij(X_j | X_i, V)

    over X_i in ``candidates[i]``. Unlike the most likely particle of each belief on
    its own, the parts chosen this way agree with each other under the conditionals.

    Parameters
    ----------
    candidates : 10 arrays, part i's of shape (n_i, 5)
    log_phi : 10 arrays, part i's of shape (n_i,): log phi(I | X_i) at its candidates
    pairwise : :func:`kinematic_pairwise` of these candidates, if already computed

    Returns
    -------
    X : ndarray of shape (10, 5);  score : float, the maximised sum
    """
    pairwise = kinematic_pairwise(model, view, candidates) if pairwise is None else pairwise
    idx, score = nbp.tree_max_product(KINEMATIC_EDGES, log_phi, lambda a, b: pairwise[(a, b)])
    return np.stack([candidates[p][i] for p, i in enumerate(idx)]), score


def kinematic_pairwise(model: LimbModel, view: int, candidates: list) -> dict:
    """log psi^K_ij(X_j | X_i, V) between all candidates of every kinematic edge:
    ``{(i, j): ndarray (n_i, n_j)}``."""
    return {(a, b): model.conditional(view, a, b).log_density(candidates[a], candidates[b])
            for a, b in KINEMATIC_EDGES}


def joint_samples(model: LimbModel, view: int, candidates: list, log_phi: list, n: int,
                  rng: np.random.Generator, pairwise: dict | None = None) -> np.ndarray:
    """n whole configurations (n, 10, 5) drawn from the same tree distribution over the
    candidates as :func:`joint_map` maximises (:func:`stages.nbp.tree_sample`): 2D
    poses whose parts fit together, unlike independent draws from each part's belief."""
    pairwise = kinematic_pairwise(model, view, candidates) if pairwise is None else pairwise
    idx = nbp.tree_sample(KINEMATIC_EDGES, log_phi, lambda a, b: pairwise[(a, b)], n, rng)
    return np.stack([candidates[p][idx[:, p]] for p in range(N_PARTS)], axis=1)


def screen_views(features, proposals: list, model: LimbModel, colour_model=None,
                 effective_points: float | None = None,
                 scored: tuple[list, list] | None = None) -> np.ndarray:
    """A score per view (8,): log p(V) plus the joint MAP's value over the bottom-up
    proposals (:func:`joint_map`). The part likelihoods, without occlusion, do not
    depend on the view and are evaluated once (or given: ``scored``, the proposals'
    :func:`_scored_candidates`); each view costs one max-product."""
    cand, log_phi = scored or _scored_candidates([q.states for q in proposals], features,
                                                 model, colour_model, effective_points)
    return np.array([joint_map(model, v, cand, log_phi)[1] + np.log(model.view_prior[v])
                     for v in range(N_VIEWS)])


def _clip_states(X: np.ndarray) -> np.ndarray:
    """Part states in their valid ranges (angle wrapped, scale > 0, f in [0, 1.2])."""
    X = np.array(X, float)
    X[:, 2] = wrap_angle(X[:, 2])
    X[:, 3] = np.maximum(X[:, 3], 1e-3)
    X[:, 4] = np.clip(X[:, 4], 0.0, 1.2)
    return X


def _scored_candidates(states: list, features, model: LimbModel, colour_model=None,
                       effective_points: float | None = None) -> tuple[list, list]:
    """Per part: its candidate states (n_i, 5), clipped to their valid ranges, and their
    log phi without occlusion (the parts in front are not chosen yet), which is the
    same in every view."""
    loglik = _likelihood(features, model, 0, colour_model, None, effective_points)
    cand = [_clip_states(X) for X in states]
    return cand, [loglik(p, X, None) for p, X in enumerate(cand)]


def _map_candidates(res: nbp.PampasResult, proposals: tuple[list, list], features,
                    model: LimbModel, colour_model=None,
                    effective_points: float | None = None) -> tuple[list, list]:
    """Per part: its belief particles and its bottom-up proposals, with their log phi;
    ``proposals`` are the proposals' :func:`_scored_candidates`, scored once per frame."""
    bel, bel_phi = _scored_candidates([b.x for b in res.beliefs], features, model,
                                      colour_model, effective_points)
    prop, prop_phi = proposals
    return ([np.vstack([b, q]) for b, q in zip(bel, prop)],
            [np.concatenate([b, q]) for b, q in zip(bel_phi, prop_phi)])


def infer_frame(features, states: np.ndarray, scores: np.ndarray, model: LimbModel,
                config: Nbp2dConfig, rng: np.random.Generator,
                colour_model=None) -> FrameResult:
    """PAMPAS for one frame.

    Every view is first screened (``config.screen``: the joint MAP over the bottom-up
    proposals, :func:`screen_views`, or a short, small PAMPAS run); the
    ``config.views`` best are solved in full; the view posterior comes from their
    joint scores.

    Parameters
    ----------
    features : stages.features.Features of the frame
    states : ndarray of shape (10, K, 5), scores : ndarray of shape (10, K)
        The frame's bottom-up proposals (§4.1).
    """
    proposals = make_proposals(states, scores, config)
    ep = config.effective_points
    S = config.joint_samples
    scored = None      # the proposals' log phi, once, for the screen and the candidates
    if config.screen == "tree" or config.joint_map or S > 0:
        scored = _scored_candidates([q.states for q in proposals], features, model,
                                    colour_model, ep)
    if config.screen == "tree":
        screen = screen_views(features, proposals, model, colour_model, ep, scored)
    else:
        screen = np.array([_solve_view(features, proposals, model, v, colour_model,
                                       config.screen_particles, config.screen_iter, rng,
                                       ep)[2] for v in range(N_VIEWS)])
    chosen = np.argsort(-screen)[:config.views]
    full = {int(v): _solve_view(features, proposals, model, int(v), colour_model,
                                config.n_particles, config.n_iter, rng, ep) for v in chosen}
    n = config.n_particles

    def top(res):
        st = np.stack([b.x[:n] for b in res.beliefs])
        w = np.stack([np.exp(b.log_w[:n] - logsumexp(b.log_w[:n])) for b in res.beliefs])
        return st, w

    # every solved view and its mirror interpretation: the same part candidates with
    # left and right exchanged, seen from the mirrored view (limbs2d.mirror_view;
    # silhouettes alone hardly tell them apart, the video's continuity will choose, see
    # choose_views); each one's configuration is the joint MAP over its candidates,
    # or with the block ascent (union_block_sweeps) the view's polished MAP and its mirror
    cands = []
    mirror = list(PART_MIRROR)
    block = config.joint_map and config.union_weight > 0 and config.union_block_sweeps > 0
    for v, (res, X, score) in full.items():
        st, w = top(res)
        vm = mirror_view(v)
        J = Jm = np.zeros((0, N_PARTS, 5))
        if config.joint_map or S > 0:
            cand, log_phi = _map_candidates(res, scored, features, model, colour_model, ep)
            pw = kinematic_pairwise(model, v, cand)
            if S > 0:
                J = joint_samples(model, v, cand, log_phi, S, rng, pw)
            if not block:        # the mirror's own candidates, under its view's conditionals
                cand_m, log_phi_m = [cand[p] for p in mirror], [log_phi[p] for p in mirror]
                pw_m = kinematic_pairwise(model, vm, cand_m)
                if S > 0:
                    Jm = joint_samples(model, vm, cand_m, log_phi_m, S, rng, pw_m)
        if block:
            # limbs moved to unexplained silhouette; the mirror is then X's own (an
            # ascent of its own may relabel single limbs, which the video cannot undo)
            X0 = joint_map(model, v, cand, log_phi, pw)[0]
            X = union2d.union_block_search(model, v, cand, log_phi[0], pw, X0, features,
                                           config.union_weight, config.union_block_sweeps,
                                           config.union_pair_blocks, config.torso_starts)[0]
            Xm, Jm = X[mirror], J[:, mirror]
        elif config.joint_map:
            X = joint_map(model, v, cand, log_phi, pw)[0]
            Xm = joint_map(model, vm, cand_m, log_phi_m, pw_m)[0]
            if config.union_weight <= 0:
                score = joint_score(model, v, X, _likelihood(features, model, v,
                                                             colour_model, rng, ep))
        else:
            Xm = X[mirror]
        cands.append((v, score, st, w, X, J))
        score_m = None if config.union_weight > 0 else joint_score(   # else rescored below
            model, vm, Xm, _likelihood(features, model, vm, colour_model, rng, ep))
        cands.append((vm, score_m, st[mirror], w[mirror], Xm, Jm))
    if config.union_weight > 0:
        cands = [rescore(c[:5], features, model, config, rng) + (c[5],) for c in cands]
    cands.sort(key=lambda c: -c[1])
    scores_v = np.full(N_VIEWS, -np.inf)
    for v, score, *_ in cands:
        scores_v[v] = max(scores_v[v], score)
    post = np.exp(scores_v - logsumexp(scores_v))
    distance = edge_distance_map(features, config.edge_band_px)
    return FrameResult(views=np.array([c[0] for c in cands]),
                       scores=np.array([c[1] for c in cands]),
                       states=np.stack([c[2] for c in cands]),
                       weights=np.stack([c[3] for c in cands]),
                       map_states=np.stack([c[4] for c in cands]), view_posterior=post,
                       joint=np.stack([c[5] for c in cands]),
                       edge_px=np.array([occlusion_edge_px(distance, model, int(c[0]), c[4])
                                         for c in cands]))


def rescore(cand: tuple, features, model: LimbModel, config: Nbp2dConfig,
            rng: np.random.Generator) -> tuple:
    """A candidate (view, score, states, weights, X) scored by the whole-body
    configuration score of :mod:`stages.union2d`, after its local ascent when
    ``config.refine_sweeps`` > 0."""
    view, _, st, w, X = cand
    if config.refine_sweeps:
        X, score = union2d.refine_configuration(model, view, X, features,
                                                config.union_weight, rng,
                                                config.refine_sweeps)
    else:
        score = union2d.configuration_score(model, view, X, features, config.union_weight)
    return view, score, st, w, X


def choose_views(views: np.ndarray, scores: np.ndarray, switch_cost: float,
                 maps: np.ndarray | None = None, motion_px: float | None = None) -> np.ndarray:
    """The most probable sequence of candidate interpretations over a video (Viterbi).

    Each frame t offers candidates (views ``views[t]`` (k,) with scores ``scores[t]``,
    log p of their most likely configuration). Moving between views costs
    ``switch_cost`` per 45° bin (a person turns smoothly); with ``maps`` (T, k, 10, 5)
    the parts' centres moving by d pixels between frames also cost
    sum d^2 / (2 motion_px^2) (parts keep their identity from frame to frame).

    Parameters
    ----------
    views, scores : ndarray of shape (T, k)

    Returns
    -------
    ndarray of shape (T,): the chosen candidate index per frame.
    """
    d = np.abs(views[:-1, :, None] - views[1:, None, :]) % N_VIEWS
    d = np.minimum(d, N_VIEWS - d)                                     # (T-1, k, k)
    trans = switch_cost * d.astype(float)
    if maps is not None and motion_px:
        c = maps[..., :2]                                              # (T, k, 10, 2)
        move = np.sum((c[:-1, :, None] - c[1:, None, :]) ** 2, axis=(-1, -2))
        trans = trans + move / (2 * motion_px ** 2)
    return nbp.viterbi(scores, -trans)


# ------------------------------------------------------------------ limb identity
#: The limb pairs whose left and right members a frame's reading may have exchanged on
#: its own: name -> (left parts, right parts), indices of PART_NAMES (the block
#: ascent's own pairs, :data:`stages.union2d.LIMB_PAIRS`).
LIMB_PAIRS = dict(zip(("arms", "legs"), union2d.LIMB_PAIRS))


#: How much more probable (log units) a labelled frame's nearer reading must be under
#: its labels for :func:`limb_exchanges` to hold the frame to it.
LABEL_HOLD = 1.0


def exchange_permutation(pair: str) -> np.ndarray:
    """The part permutation (10,) that exchanges the left and right members of
    ``pair`` ("arms" or "legs"): ``X[perm]`` is the reading with them exchanged
    (:data:`PART_MIRROR` on the pair's parts)."""
    parts = list(sum(LIMB_PAIRS[pair], ()))
    perm = np.arange(N_PARTS)
    perm[parts] = np.asarray(PART_MIRROR)[parts]
    return perm


def _pair_markers(pair: str) -> list[int]:
    """The pair's six markers (indices of MARKER_NAMES): its parts' axis ends."""
    names = [n for p in sum(LIMB_PAIRS[pair], ()) for n in PART_AXES[p]]
    return sorted({MARKER_INDEX[n] for n in names})


def _marker_permutation(pair: str) -> np.ndarray:
    """The marker permutation (15,) of :func:`exchange_permutation`
    (:data:`MARKER_MIRROR` on the pair's markers)."""
    idx = _pair_markers(pair)
    perm = np.arange(len(MARKER_INDEX))
    perm[idx] = np.asarray(MARKER_MIRROR)[idx]
    return perm


def limb_exchanges(markers2d: np.ndarray, person: np.ndarray, motion_px: float,
                   cost: float, label_prior=None,
                   edge_gain: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Which frames' arms and legs to read the other way round, so that each limb keeps
    its identity over the video.

    A frame's most likely reading may take the left arm (leg) for the right and the
    right for the left: the silhouette is the same, and the view sequence
    (:func:`choose_views`) moves whole readings, not single limb pairs. Seen from
    frame to frame, an exchanged pair jumps: its left markers land where the right
    ones were. For each pair on its own, the exchange e_t in {0, 1} of every frame is
    chosen by Viterbi, maximising

        sum_t (g_t - c) e_t - sum_t |M_t(e_t) - M_t+1(e_t+1)|^2 / (2 sigma^2)

    with M_t(e) the pair's six markers (px) read with exchange e, sigma
    ``motion_px``, c ``cost`` and g_t what the frame's own image says for the exchange
    (``edge_gain``, :func:`exchange_edge_gain`; 0 without): an exchange must buy more
    continuity and image evidence than it costs, so a frame keeps the 2D stage's
    reading unless its neighbours or its edges say otherwise.
    Frames without a person (``person`` False) link to nothing, and so do two frames
    whose pair has a non-finite marker. The cost of a link is symmetric in its two
    frames, so the chain reads the same either way.

    Parameters
    ----------
    markers2d : ndarray of shape (T, 15, 2)   the chosen readings' markers (px)
    person : ndarray of shape (T,), bool
    edge_gain : optional dict pair name -> ndarray (T,), g_t in log units
    label_prior : optional f(markers2d (T, 2, 15, 2)) -> (T, 2), what labelled
        frames add to each frame's two readings (:func:`label_log_prior`): where the
        two differ by more than ``LABEL_HOLD``, the frame takes the reading nearer its
        labels (a hard constraint; where the labels leave the pair out, they do not)

    Returns
    -------
    dict pair name -> bool ndarray (T,): the frames to exchange that pair in.
    """
    m = np.asarray(markers2d, float)
    person = np.asarray(person, bool)
    linked = person[:-1] & person[1:]                                  # (T-1,)
    out = {}
    for pair in LIMB_PAIRS:
        both = np.stack([m, m[:, _marker_permutation(pair)]], axis=1)   # (T, 2, 15, 2)
        M = both[:, :, _pair_markers(pair)]                             # (T, 2, 6, 2)
        move = np.sum((M[:-1, :, None] - M[1:, None]) ** 2, axis=(-1, -2))   # (T-1, 2, 2)
        linked_move = linked[:, None, None] & np.isfinite(move)
        pairwise = np.where(linked_move, -move / (2 * motion_px ** 2), 0.0)
        unary = np.zeros((len(m), 2))
        unary[:, 1] = -cost
        if edge_gain is not None:
            unary[:, 1] += np.nan_to_num(edge_gain[pair])
        if label_prior is not None:      # a labelled frame keeps the reading nearer
            lp = label_prior(both)        # its labels, whatever its neighbours say
            held = np.abs(lp[:, 0] - lp[:, 1]) > LABEL_HOLD
            unary[held, np.argmin(lp[held], axis=1)] = -np.inf
        out[pair] = nbp.viterbi(unary, pairwise) == 1
    return out


def exchange_edge_gain(distance: np.ndarray, model: LimbModel, view: int, X: np.ndarray,
                       weight: float) -> dict[str, float]:
    """What one frame's image edges say (log units) for exchanging each limb pair of
    its reading X (10, 5) in ``view``: ``weight`` times how much nearer the edges the
    exchanged reading's visible outline lies (:func:`occlusion_edge_px`, the view
    sequence's own term): the silhouette is the same, but the front limb's outline,
    which the view's depth order puts on the other limb, is not. Each pair's gain is
    taken with the other pair as X reads it."""
    base = occlusion_edge_px(distance, model, view, X)
    return {pair: weight * (base - occlusion_edge_px(distance, model, view,
                                                       X[exchange_permutation(pair)]))
            for pair in LIMB_PAIRS}


def apply_exchanges(a: np.ndarray, exchanges: dict[str, np.ndarray],
                    axis: int) -> np.ndarray:
    """``a`` (T, ...) with the parts along ``axis`` (of length 10) permuted by
    :func:`exchange_permutation` in the frames ``exchanges`` names."""
    out = np.array(a, copy=True)
    for pair, frames in exchanges.items():
        idx = np.flatnonzero(frames)
        if len(idx):
            out[idx] = np.take(out[idx], exchange_permutation(pair), axis=axis)
    return out


# ------------------------------------------------------------------ occlusion edges
#: Distances to image edges are read up to this (px): an outline point farther from
#: any edge is simply wrong, however far.
EDGE_TRUNCATE_PX = 10.0
#: Outline points per side of a part.
EDGE_POINTS = 8


def edge_distance_map(features, band_px: int) -> np.ndarray:
    """Distance (px, float32 (H, W)) to the nearest Canny edge of the frame
    (``features.edges``) within ``band_px`` of its foreground (p > 0.5): the person's
    outline and the edges inside it, not the scene's clutter; EDGE_TRUNCATE_PX
    everywhere when there is none."""
    edges = person_edges(features.edges, np.asarray(features.fg) > 0.5, band_px)
    return distance_to(edges, EDGE_TRUNCATE_PX)


def occlusion_edge_px(distance: np.ndarray, model: LimbModel, view: int,
                      X: np.ndarray) -> float:
    """How far (px) a configuration's visible outline lies from the image edges.

    EDGE_POINTS points along each long side of every part's trapezoid; those inside a
    part in front of it in ``view``'s depth order (``model.occluders``) are hidden and
    left out; the rest read ``distance`` (:func:`edge_distance_map`, nearest pixel,
    truncated at EDGE_TRUNCATE_PX) and are averaged.

    The silhouette is the same for a reading and its left/right-exchanged mirror; where
    two limbs overlap, the edges inside it are not: the front limb's outline crosses
    the one behind it. Of the two readings, the one whose depth order puts the right
    limb in front explains those edges.

    Parameters
    ----------
    distance : ndarray of shape (H, W)
    X : ndarray of shape (10, 5)
    """
    c = part_corners(np.asarray(X, float))                              # (10, 4, 2)
    s = ((np.arange(EDGE_POINTS) + 0.5) / EDGE_POINTS)[None, :, None]
    pts = np.concatenate([c[:, None, 0] + s * (c[:, None, 1] - c[:, None, 0]),
                          c[:, None, 3] + s * (c[:, None, 2] - c[:, None, 3])], axis=1)
    visible = np.ones(pts.shape[:2], bool)                              # (10, 2 EDGE_POINTS)
    for p in range(N_PARTS):
        occ = model.occluders(view, p)
        if occ:
            visible[p] = ~inside_trapezoids(pts[p][None], X[occ], occ)[0]
    q = pts[visible]
    if len(q) == 0:
        return EDGE_TRUNCATE_PX
    H, W = distance.shape
    x = np.clip(np.round(q[:, 0]).astype(int), 0, W - 1)
    y = np.clip(np.round(q[:, 1]).astype(int), 0, H - 1)
    return float(np.minimum(distance[y, x], EDGE_TRUNCATE_PX).mean())


# ------------------------------------------------------------------ labelled frames
def label_log_prior(markers2d: np.ndarray, frames: np.ndarray, labels: np.ndarray,
                    sigma_px: float) -> np.ndarray:
    """What a user's labelled frames add to the candidates' scores in :func:`choose_views`:

        log p(labels_t | candidate) = - sum_m |x_m - l_m|^2 / (2 sigma_px^2)

    over the given markers m of each labelled frame t (0 elsewhere). A candidate and its
    left/right-exchanged reading differ there by the limbs' separation, so the labelled
    reading wins its frame; continuity (the view and motion costs) carries it on until
    the limbs cross, where a switch costs little and the frames' own scores decide.

    Parameters
    ----------
    markers2d : ndarray of shape (T, k, 15, 2)   the candidates' markers
    frames : ndarray of shape (L,), int          the labelled frames
    labels : ndarray of shape (L, 15, 2)         their markers, NaN where not given

    Returns
    -------
    ndarray of shape (T, k)
    """
    out = np.zeros(markers2d.shape[:2])
    d2 = np.sum((markers2d[frames] - labels[:, None]) ** 2, axis=-1)     # (L, k, 15)
    out[frames] = -0.5 * np.nansum(d2, axis=-1) / sigma_px ** 2
    return out


def labelled_states(markers2d: np.ndarray, camera) -> np.ndarray:
    """Part states (L, 10, 5) of labelled frames' markers (L, 15, 2) (NaN parts where a
    marker is missing), every part at the person's scale (px per metre): fy over the
    camera depth of the point above the feet at the pelvis's standing height (the feet
    on the ground, :func:`ground_points`), or, when that ray misses the ground or a foot
    is missing, the torso's pixel length over its nominal length."""
    from .body.skeleton import PART_LENGTHS, forward_kinematics, rest_pose
    from .body.state2d import states_from_markers2d
    m = np.asarray(markers2d, float)
    ground = ground_points(m, camera)                                   # (L, 2), NaN: none
    rest = forward_kinematics(rest_pose()[None]).markers[0]
    pelvis_y = 0.1 + float(rest[MARKER_INDEX["pelvis"], 1] - rest[MARKER_INDEX["left_ankle"], 1])
    out = []
    for g, mk in zip(ground, m):
        scale = np.nan
        if np.all(np.isfinite(g)):
            z = camera.to_camera(np.array([g[0], pelvis_y, g[1]]))[2]
            scale = camera.K[1, 1] / z if z > 0 else np.nan
        if not np.isfinite(scale):
            torso = mk[MARKER_INDEX["thorax"]] - mk[MARKER_INDEX["pelvis"]]
            scale = np.linalg.norm(torso) / PART_LENGTHS[0]
        out.append(states_from_markers2d(mk, scale))
    return np.stack(out)


# ------------------------------------------------------------------ heading
def ground_points(markers2d: np.ndarray, camera, height_m: float = 0.1) -> np.ndarray:
    """Where the ankles' midpoint stands: the ray through its pixel met with the
    horizontal plane y = ``height_m`` (world +Y up), per frame.

    The midpoint of the two ankles does not depend on which is labelled left.

    Parameters
    ----------
    markers2d : ndarray of shape (T, 15, 2)
    camera : stages.body.camera.Camera

    Returns
    -------
    ndarray of shape (T, 2): world (x, z) in metres; NaN where the ray misses the plane
    (pointing above the horizon).
    """
    mid = 0.5 * (markers2d[:, MARKER_INDEX["left_ankle"]] +
                 markers2d[:, MARKER_INDEX["right_ankle"]])
    xn = camera.normalised(mid)                                        # (T, 2)
    rays = np.concatenate([xn, np.ones((len(xn), 1))], axis=1) @ camera.R   # R^T d
    C = camera.centre
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (height_m - C[1]) / rays[:, 1]
    hit = np.isfinite(s) & (s > 0)
    out = np.full((len(mid), 2), np.nan)
    out[hit] = C[[0, 2]] + s[hit, None] * rays[hit][:, [0, 2]]
    return out


def heading_log_prior(views: np.ndarray, ground: np.ndarray, camera_centre: np.ndarray,
                      fps: float, speed: float, sigma: float, depth_noise: float = 0.3,
                      smooth_s: float = 0.2, max_speed: float = 3.0) -> np.ndarray:
    """log p(v_t | V) of the candidates' views from the way the person moves.

    A walker moves the way it faces: the feet's velocity on the ground is
    v = s f + e, e ~ N(0, Sigma), f the unit facing direction, with

        Sigma = sigma^2 I + depth_noise^2 r r^T,

    r the horizontal line of sight: a ground point found from 2D ankles is far less
    certain along it (its depth) than across. The prior is the part of log N(v; s f,
    Sigma) that grows with v, s f^T Sigma^-1 v, as in
    :meth:`stages.track3d.Heading.log_prior` but without its term
    -s^2 f^T Sigma^-1 f / 2, which does not depend on the motion (it would favour the
    views facing across the line of sight, still or not). A view V
    (:func:`stages.limbs2d.view_indices`) is a facing azimuth relative to the direction
    person -> camera, psi = alpha + V 45°; V and its mirror 180° - V face opposite ways
    along the line of sight, and walking toward or away from the camera tells them
    apart (side views are their own mirror: no difference). The ground track is
    median-filtered (a frame's wrong ankles), smoothed over ``smooth_s`` seconds and
    differenced; speeds above ``max_speed`` are cut to it.

    Parameters
    ----------
    views : ndarray of shape (T, k), int      the candidates' views
    ground : ndarray of shape (T, 2)          :func:`ground_points` (NaN: unknown)
    camera_centre : ndarray of shape (3,)
    fps : float                               the video's frame rate

    Returns
    -------
    ndarray of shape (T, k); zeros where the ground track is unknown, or everywhere
    with ``speed`` 0, an unknown frame rate or fewer than 3 known frames.
    """
    out = np.zeros(views.shape)
    ok = np.all(np.isfinite(ground), axis=1)
    if speed <= 0 or fps <= 0 or ok.sum() < 3:
        return out
    t = np.arange(len(ground))
    g = np.stack([np.interp(t, t[ok], ground[ok, c]) for c in range(2)], axis=1)
    width = max(3, int(round(0.3 * fps)) | 1)                          # odd, ~0.3 s
    g = median_filter(g, size=(width, 1), mode="nearest")
    g = gaussian_filter1d(g, max(smooth_s * fps, 0.5), axis=0, mode="nearest")
    v = np.gradient(g, axis=0) * fps                                   # (T, 2) m/s
    v *= np.minimum(1.0, max_speed / np.maximum(np.linalg.norm(v, axis=1), 1e-9))[:, None]
    c = camera_centre[[0, 2]] - g
    r = c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-9)  # to the camera
    across = np.stack([-r[:, 1], r[:, 0]], axis=1)
    alpha = np.arctan2(-c[:, 1], c[:, 0])                              # (T,)
    psi = alpha[:, None] + views * (2 * np.pi / N_VIEWS)               # (T, k)
    fx, fz = np.cos(psi), -np.sin(psi)                                 # f = (x, z)
    f_al = fx * r[:, :1] + fz * r[:, 1:]
    f_ac = fx * across[:, :1] + fz * across[:, 1:]
    v_al = np.sum(v * r, axis=1, keepdims=True)
    v_ac = np.sum(v * across, axis=1, keepdims=True)
    ll = speed * (f_al * v_al / (sigma ** 2 + depth_noise ** 2) + f_ac * v_ac / sigma ** 2)
    out[ok] = ll[ok]
    return out
