import numpy as np
import pytest
import torch
from scipy import stats

from _synthetic import maps_for, room_cameras, walk
from mocap_torch.body import load_body
from mocap_torch.filter import (
    FactoredFilter,
    StaticDiffusion,
    Weights,
    lattice,
    make_diffusion,
    resample,
)
from mocap_torch.scores import FrameMaps, Likelihood


@pytest.fixture(scope="module")
def world():
    body = load_body("paper8")
    cams = room_cameras(160, 120)
    truth = walk(body, 30)
    maps = [maps_for(body, truth[i : i + 1], cams) for i in range(truth.shape[0])]
    return body, cams, truth, maps


def _track(body, maps, diffusion, seed=0, scores="PCO", root_parts="whole"):
    filt = FactoredFilter(body, Likelihood(body, scores=scores), diffusion, 30.0, seed=seed, root_parts=root_parts)
    return filt, torch.stack([filt.step(m).pose for m in maps])


def _pelvis_cm(body, poses, truth):
    return (body.joints(poses)[:, 0] - body.joints(truth)[:, 0]).norm(dim=-1) * 100


@pytest.mark.parametrize("root_parts,limit", [("own", 5.0), ("whole", 8.0)])
@pytest.mark.parametrize("name,kw", [("adaptive", {"particles": 50}), ("static", {"particles": 200, "points": 10})])
def test_tracks_a_short_walk(world, name, kw, root_parts, limit):
    body, cams, truth, maps = world
    _, poses = _track(body, maps, make_diffusion(name, **kw), root_parts=root_parts)
    err = _pelvis_cm(body, poses, truth)
    assert torch.isfinite(poses).all()
    # the torso weighted with the whole body carries last frame's swinging legs: a little less exact here
    assert err.mean() < limit, err
    # after the front/back turn has settled, the legs follow too
    j = (body.joints(poses) - body.joints(truth)).norm(dim=-1)[10:] * 100
    assert j.mean() < 12.0, j.mean(0)


def test_same_seed_same_trajectory(world):
    body, cams, truth, maps = world
    _, a = _track(body, maps[:8], make_diffusion("adaptive", particles=30), seed=3)
    _, b = _track(body, maps[:8], make_diffusion("adaptive", particles=30), seed=3)
    _, c = _track(body, maps[:8], make_diffusion("adaptive", particles=30), seed=4)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_a_restored_state_goes_on_as_the_filter_would_have(world):
    """FactoredFilter.state / restore: a filter (or another of the same body) restored to the state after
    frame k and given frame k+1 with the same random draws tracks it to the bit as the filter did then;
    what it steps on afterwards does not change the state taken."""
    body, cams, truth, maps = world
    a = FactoredFilter(body, Likelihood(body, scores="PCO"), make_diffusion("adaptive", particles=30), 30.0, seed=3)
    for m in maps[:6]:
        a.step(m)
    state, draws = a.state(), a.generator.get_state()
    want = [a.step(m).pose for m in maps[6:9]]
    for m in maps[12:15]:  # elsewhere, and backwards: none of it is kept in the state taken
        a.backward = True
        a.step(m)
    b = FactoredFilter(body, Likelihood(body, scores="PCO"), make_diffusion("adaptive", particles=30), 30.0, seed=9)
    for f in (a, b):
        f.restore(state)
        f.generator.set_state(draws)
        got = [f.step(m).pose for m in maps[6:9]]
        assert all(torch.equal(g, w) for g, w in zip(got, want))
        assert not f.backward and len(f.history) == len(a.history)


def test_static_diffusion_grid_inside_limits():
    body = load_body("paper8")
    sd = StaticDiffusion(particles=200, points=10)
    q = body.clamp(body.zero_pose(200) + 0.01 * torch.randn(200, body.D, generator=torch.Generator().manual_seed(0)))
    lw = torch.randn(200, generator=torch.Generator().manual_seed(1))
    step = body.max_step(30.0)
    for dofs in sd.stages((4,)):
        out = body.clamp(sd(q, lw, dofs, step))
        assert out.shape == (200, body.D)
        assert (out >= body.lower).all() and (out <= body.upper).all()
        best = torch.topk(lw, 20).indices
        # each survivor gets K regular points over [q - step, q + step] in that dof
        parent = q[best].repeat_interleave(10, 0)
        off = (out[:, 4] - parent[:, 4]).reshape(20, 10) / step[4]
        expect = torch.linspace(-0.9, 0.9, 10)
        assert torch.allclose(torch.sort(off, 1).values, expect.expand(20, 10), atol=1e-4)
        others = [d for d in range(body.D) if d != 4]
        assert torch.equal(out[:, others], parent[:, others])


def test_lattice_is_regular_in_every_axis():
    pts = lattice(10, 4)
    for d in range(4):
        assert torch.allclose(torch.sort(pts[:, d]).values, torch.linspace(-0.9, 0.9, 10), atol=1e-6)


@pytest.mark.parametrize("scheme", ["systematic", "multinomial", "stratified"])
def test_children_proportional_to_weights(scheme):
    g = torch.Generator().manual_seed(0)
    w = torch.tensor([0.5, 0.25, 0.15, 0.07, 0.03], dtype=torch.float64)
    n = 20000
    idx = resample(Weights(torch.log(w)), n, scheme, g)
    counts = np.bincount(idx.numpy(), minlength=5)
    chi2, p = stats.chisquare(counts, w.numpy() * n)
    assert p > 0.001, (counts, p)
    if scheme == "systematic":  # systematic resampling is within one child of n w_i
        assert (np.abs(counts - w.numpy() * n) <= 1).all()


def test_unknown_names_list_known():
    with pytest.raises(ValueError, match="multinomial"):
        resample(torch.zeros(3), 3, "nope")
    with pytest.raises(ValueError, match="adaptive"):
        make_diffusion("nope")


def test_weights_are_safe():
    w = Weights(torch.tensor([-1e30, -1e30, float("nan")]))
    assert torch.allclose(w.normalised, torch.tensor([0.5, 0.5, 0.0]))  # NaN counts as impossible
    w = Weights(torch.tensor([-float("inf"), float("nan")]))
    assert torch.allclose(w.normalised, torch.full((2,), 0.5))
    w = Weights(torch.tensor([1000.0, 0.0]))
    assert w.normalised[0] == 1.0 and w.ess == pytest.approx(1.0)


def test_occlusion_gives_no_nan_and_tracking_resumes(world):
    body, cams, truth, maps = world
    empty = FrameMaps(
        cams,
        torch.zeros_like(maps[0].silhouette),
        torch.full_like(maps[0].distance, 30.0),
        torch.zeros(4),
        30.0,
    )
    seq = maps[:12] + [empty] * 6 + maps[18:]
    filt, poses = _track(body, seq, make_diffusion("adaptive", particles=50))
    assert torch.isfinite(poses).all()
    err = _pelvis_cm(body, poses, truth)
    assert err[-5:].mean() < 8.0, err


def test_reinitialises_when_lost(world):
    body, cams, truth, maps = world
    filt = FactoredFilter(body, Likelihood(body, scores="PC"), make_diffusion("adaptive", particles=50), 30.0, lost_frames=3)
    filt.step(maps[0])
    far = truth[0].clone()
    far[0] += 1.5  # teleport the filter 1.5 m away
    filt.reset(far)
    flags = [filt.step(m).reinitialised for m in maps[1:10]]
    assert any(flags)
    last = filt.history[-1]
    assert float((body.joints(last[None])[0, 0] - body.joints(truth[9:10])[0, 0]).norm()) < 0.1


@pytest.mark.parametrize("search_every", [0, 3])
def test_a_filter_far_from_the_subject_is_brought_back_by_the_periodic_search(world, search_every):
    """Teleported 3 m away and never lost (``lost_fit=0``), the filter is brought back by the search's
    hypothesis (``search_every``), on a frame marked as a re-initialisation; without it, it walks back
    a step at a time (about 0.25 m a frame here) and is still far away after 7 frames."""
    body, cams, truth, maps = world
    filt = FactoredFilter(body, Likelihood(body, scores="PC"), make_diffusion("adaptive", particles=50), 30.0, lost_fit=0.0, search_every=search_every)
    filt.step(maps[0])
    far = truth[0].clone()
    far[0] += 3.0
    filt.reset(far)
    flags = [filt.step(m).reinitialised for m in maps[1:8]]
    err = float((body.joints(filt.history[-1][None])[0, 0] - body.joints(truth[7:8])[0, 0]).norm())
    if search_every:
        assert any(flags) and err < 0.1, (flags, err)
    else:
        assert not any(flags) and err > 0.5, (flags, err)


def _heading_error_deg(body, poses, truth):
    """Per frame, the angle (degrees) between the estimate's hip line and the truth's, seen from above."""
    li, ri = body.joint_names.index("LHip"), body.joint_names.index("RHip")

    def angle(q):
        j = body.joints(q)
        v = j[:, li, :2] - j[:, ri, :2]
        return torch.atan2(v[:, 1], v[:, 0])

    d = torch.remainder(angle(poses) - angle(truth) + np.pi, 2 * np.pi) - np.pi
    return d.abs() * 180 / np.pi


@pytest.mark.parametrize("turn_every", [0, 4])
def test_a_subject_tracked_facing_the_wrong_way_is_turned_around(world, turn_every):
    """Started facing away from the truth (turned around, the limbs exchanged), the filter turns
    the subject back by the turned hypothesis (``turn_every``); without it (and without O's walking
    direction) the silhouettes keep it facing the wrong way."""
    body, cams, truth, maps = world
    filt = FactoredFilter(body, Likelihood(body, scores="PC"), make_diffusion("adaptive", particles=50), 30.0, turn_every=turn_every)
    filt.reset(body.turned_around(truth[0]))
    poses = torch.stack([filt.step(m).pose for m in maps[1:16]])
    err = _heading_error_deg(body, poses, truth[1:16])[-5:]
    if turn_every:
        assert err.max() < 45.0, err
    else:
        assert err.min() > 90.0, err


def _walked_facing_the_right_way(world, **settings):
    """A PCO filter of ``settings`` started on the truth and stepped through frames 1-9 of the walk, never turned."""
    body, cams, truth, maps = world
    filt = FactoredFilter(body, Likelihood(body, scores="PCO"), make_diffusion("adaptive", particles=50), 30.0, **settings)
    filt.reset(truth[0])
    for m in maps[1:10]:
        assert not filt.step(m).turned
    return filt


def _read_backwards(filt, truth, k: int) -> None:
    """The filter's output ``k`` (an index of its history) moved 0.5 m ahead along the walk's heading at frame 9:
    the displacement that starts there reads as a step backwards."""
    body = filt.body
    (tx, ty, _), h = body.position_dofs, float(truth[9, body.heading_dof])
    filt.history[k] = filt.history[k].clone()
    filt.history[k][tx] += 0.5 * np.cos(h)
    filt.history[k][ty] += 0.5 * np.sin(h)


@pytest.mark.parametrize("persist", [1, 3])
def test_a_step_backwards_misread_for_two_frames_turns_the_subject_only_at_once(world, persist):
    """O's rule (``turn_every=0``: it turns outright) on a walk tracked facing the right way, whose
    displacement reads backwards for two frames (the outputs ``lag`` frames back moved 0.5 m ahead, as
    a side step read through the estimate's jitter may): acting at once (``turn_persist=1``) it turns the
    subject around; waiting for three frames in a row (``turn_persist=3``) it never does."""
    body, cams, truth, maps = world
    filt = _walked_facing_the_right_way(world, turn_every=0, turn_persist=persist)
    lag = filt.settings.orientation_lag
    for k in (-1 - lag, -lag):  # the next two steps' displacements start there
        _read_backwards(filt, truth, k)
    turned = [filt.step(m).turned for m in maps[10:16]]
    if persist == 1:
        assert turned[0], turned
    else:
        assert not any(turned), turned
        assert float(_heading_error_deg(body, filt.history[-1][None], truth[15:16]).max()) < 45.0


def test_the_search_offers_the_best_pose_facing_the_other_way(world):
    """initial_poses: the search's best pose, and the best ones a quarter, a half and three quarters of a turn from it.

    On this walk's first frame the best is the front/back confusion (facing 180 degrees
    away): one of the others faces the right way.
    """
    from mocap_torch.cameras import floor_bounds
    from mocap_torch.filter import initial_poses, initialise_pose

    body, cams, truth, maps = world
    lik = Likelihood(body, scores="PC")
    poses = initial_poses(body, lik, maps[0], floor_bounds(cams), turns=True)
    assert poses.shape == (4, body.D)
    h = poses[:, body.heading_dof]
    turns = h[1:] - h[0] - torch.tensor([0.5, 1.0, -0.5]) * np.pi  # each within 45 degrees of its turn
    assert bool((torch.cos(turns) > np.cos(np.pi / 4) - 1e-4).all()), turns
    one, _ = initialise_pose(body, lik, maps[0], floor_bounds(cams))
    torch.testing.assert_close(one, poses[0])
    assert float(_heading_error_deg(body, poses, truth[:1].expand(4, -1)).min()) < 45.0


def test_tracked_backwards_o_keeps_the_walking_direction(world):
    """``backward`` (``filter.start=backward``: the start tracked back from the body-shape pass):
    the frames come last first, and O's displacement is still the walk's in time's order, so a
    subject walking forwards is not turned around; the filter arrives at the first frame facing
    the right way."""
    body, cams, truth, maps = world
    filt = FactoredFilter(body, Likelihood(body, scores="PCO"), make_diffusion("adaptive", particles=50), 30.0)
    filt.reset(truth[-1])
    filt.backward = True
    back = torch.stack([filt.step(m).pose for m in reversed(maps[:-1])]).flip(0)  # frames 0 .. 28
    tx, ty, _ = body.position_dofs
    walked = truth[-1, [tx, ty]] - truth[0, [tx, ty]]
    assert float(filt.displacement() @ walked) > 0  # the way the subject walks, not the way the frames came
    err = _heading_error_deg(body, back, truth[:-1])
    assert err.max() < 45.0, err
    assert float(_pelvis_cm(body, back, truth[:-1]).mean()) < 8.0
    # the estimate there takes the search's place (Tracker.calibrate_shape)
    filt.forget(back[0])
    assert filt.particles is None and not filt.backward and not filt.history
    first = filt.step(maps[0])
    assert first.reinitialised and filt.start_pose is None
    assert float(_heading_error_deg(body, first.pose[None], truth[:1])[0]) < 45.0


@pytest.mark.parametrize("hull_search", [0, 32])
def test_a_lost_leg_is_found_where_the_hull_puts_its_foot(world, hull_search):
    """The left leg kicked 1.2 rad forwards, the rest on the truth: with candidates aimed at the visual
    hull's feet the ankle is back within 8 cm after two frames; without them (and without the limb
    lattice) the filter's steps cannot bring it back so soon."""
    body, cams, truth, maps = world
    filt = FactoredFilter(
        body, Likelihood(body, scores="PC"), make_diffusion("adaptive", particles=50), 30.0, seed=1,
        limb_search=0, hull_search=hull_search, refine="none", turn_every=0,
    )  # fmt: skip
    lost = truth[10].clone()
    flex, knee = body.dof_names.index("lhip_flex"), body.dof_names.index("lknee")
    lost[flex], lost[knee] = 1.2, 0.0
    filt.reset(lost)
    ankle = body.joint_names.index("LAnkle")
    for i in (10, 11):
        pose = filt.step(maps[i]).pose
    err = float((body.joints(pose[None])[0, ankle] - body.joints(truth[11:12])[0, ankle]).norm()) * 100
    start = float((body.joints(lost[None])[0, ankle] - body.joints(truth[11:12])[0, ankle]).norm()) * 100
    assert start > 40.0
    assert (err < 8.0) if hull_search else (err > 20.0), err


def test_translation_prediction_moves_only_the_root_across_the_floor(world):
    """filter.predict: ``translation`` moves the particles' tx and ty on by the estimate's last change times
    ``predict_gain`` (capped at one frame's step), nothing else; ``velocity`` every degree of freedom;
    ``none`` nothing; and none of them before two estimates."""
    body = world[0]
    n = body.dof_names
    tx, ty = n.index("tx"), n.index("ty")
    q = body.clamp(body.zero_pose(4) + 0.05)
    moved = {}
    for predict in ("none", "velocity", "translation"):
        f = FactoredFilter(body, Likelihood(body, scores="PCO"), make_diffusion("adaptive", particles=4), 30.0, predict=predict, predict_gain=0.5)
        assert torch.equal(f.predicted(q), q)  # no estimates yet
        a = body.clamp(body.zero_pose(1)[0] + 0.05)
        b = a.clone()
        b[tx] += 0.04
        b[ty] += 10.0  # far more than a frame's step: capped
        b[n.index("lknee")] += 0.2
        f.history = [a, b]
        moved[predict] = f.predicted(q) - q
    assert torch.equal(moved["none"], torch.zeros_like(q))
    step = FactoredFilter(body, Likelihood(body, scores="PCO"), make_diffusion("adaptive", particles=4), 30.0).step_size
    t = moved["translation"]
    assert torch.allclose(t[:, tx], torch.full((4,), 0.02, dtype=q.dtype))
    assert torch.allclose(t[:, ty], step[ty].expand(4))
    others = [d for d in range(body.D) if d not in (tx, ty)]
    assert torch.equal(t[:, others], torch.zeros_like(t[:, others]))
    v = moved["velocity"]
    assert torch.allclose(v[:, [tx, ty]], t[:, [tx, ty]])
    assert torch.allclose(v[:, n.index("lknee")], torch.full((4,), 0.1, dtype=q.dtype))


def test_the_predicted_translation_keeps_the_pelvis_up_with_a_walk(world):
    """A random walk's estimate trails a walking subject's pelvis along the way, forwards in time and
    tracked back (the start pass's way back, ``filter.backward``); with the root's translation predicted it
    does not. A straight walk at 2 m/s; the mean error along the travel, frames 5-28 of 30, in cm."""
    body, cams = world[0], world[1]
    truth = walk(body, 30)
    truth[:, body.dof_names.index("tx")] = 1.5 + 2.0 * torch.arange(30, dtype=body.dtype) / 30
    maps = [maps_for(body, truth[i : i + 1], cams) for i in range(30)]
    for back in (False, True):
        order = list(range(30))[::-1] if back else list(range(30))
        trail = {}
        for predict in ("none", "translation"):
            f = FactoredFilter(body, Likelihood(body, scores="PCO"), make_diffusion("adaptive", particles=50), 30.0, seed=0, predict=predict)
            f.backward = back
            poses = torch.stack([f.step(maps[i]).pose for i in order])
            p, g = body.joints(poses)[:, 0, :2], body.joints(truth[order])[:, 0, :2]
            travel = g[2:] - g[:-2]
            travel = travel / travel.norm(dim=-1, keepdim=True)
            trail[predict] = float(-((p - g)[1:-1] * travel).sum(-1)[4:].mean() * 100)
        assert trail["none"] > 0.3, (back, trail)
        assert abs(trail["translation"]) < 0.5 * trail["none"], (back, trail)


@pytest.mark.parametrize("judge", ["scores", "both"])
def test_a_walk_read_backwards_turns_the_subject_only_where_the_images_agree(world, judge):
    """The turn test (``turn_every``) on a walk tracked facing the right way whose displacement reads
    backwards (the outputs ``lag`` frames back moved 0.5 m ahead, as a step backwards would make it, or
    the estimate's jitter): judged by the fused score (``turn_judge=scores``) O's walking direction turns
    the subject around, against the silhouettes; with ``both`` the turned set must not explain the images
    (P and C) worse by the margin either, and the subject keeps facing the right way."""
    body, cams, truth, maps = world
    filt = _walked_facing_the_right_way(world, turn_persist=1, turn_judge=judge)
    turned = []
    for m in maps[10:14]:
        _read_backwards(filt, truth, -1 - filt.settings.orientation_lag)  # the next step's displacement starts there
        turned.append(filt.step(m).turned)
    err = float(_heading_error_deg(body, filt.history[-1][None], truth[13:14]).max())
    if judge == "scores":
        assert any(turned) and err > 90.0, (turned, err)
    else:
        assert not any(turned) and err < 45.0, (turned, err)
