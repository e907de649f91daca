"""Manipulation learning over many arm scenes (issue 14): scenes, demonstrators, Eq. 4, planning."""

from __future__ import annotations

import shutil
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import hioc
from hioc.errors import HiocError, InvalidDemonstrationError, InvalidParameterError
from hioc.estimators.manipulation import (
    MultiSceneMaxEntIOC,
    SceneGraph,
    multi_scene_objective,
    scene_objective,
)
from hioc.estimators.selection import select_l2
from hioc.experiments.manipulation_data import build_scene_graphs, make_demonstrations
from hioc.planning.layout import GoalLayout, goal_layout
from hioc.worlds.arm import DEFAULT_GROUPS, ArmFeatures, Box, TaskScene, evaluate_trajectory
from hioc.worlds.arm.demonstrators import (
    USERS,
    ArmDemonstration,
    collision_only_trajectory,
    demonstrate,
    demonstrate_from,
    expert_cost,
)
from hioc.worlds.arm.learning import (
    check_demonstration,
    cost_along,
    plan_paths,
    scene_graph,
    skip_scene_graph,
)
from hioc.worlds.arm.learning_scenes import make_learning_scene


@pytest.fixture(scope="module")
def laptop_scenes(tmp_path_factory):
    """Three laptop scenes with one quick demonstration each, on 1,500-node graphs."""
    tmp = tmp_path_factory.mktemp("scenes")
    rng = np.random.default_rng(0)
    out = []
    for i in range(3):
        ts = make_learning_scene("laptop", seed=i)
        demo = demonstrate(ts, USERS[i], rng, max_iter=15)
        sg = scene_graph(ts, [demo], tmp / f"s{i}", n_nodes=1500, k=8, rng=rng)
        out.append((ts, demo, sg))
    return out


def test_barrier_makes_the_straight_line_collide():
    for seed in range(3):
        ts = make_learning_scene("move_can", seed=seed)
        assert ts.scene.objects[-1].name == "barrier"
        assert evaluate_trajectory(ts, ts.straight_line(50)).in_collision_pct > 0


def test_expert_cost_matches_its_terms_and_prefers_the_demonstration():
    ts = make_learning_scene("laptop", seed=1)
    user = USERS[0]
    demo = demonstrate(ts, user, np.random.default_rng(1), max_iter=40)
    line = ts.straight_line(demo.q.shape[0])
    u = expert_cost(ts, np.stack([demo.q, line]), user)
    assert u[0] < u[1]  # the optimiser improved on its straight-line neighbourhood
    np.testing.assert_array_equal(demo.q[0], ts.start)
    np.testing.assert_array_equal(demo.q[-1], ts.goal)
    assert np.all(demo.q >= ts.arm.lower) and np.all(demo.q <= ts.arm.upper)


def test_collision_only_planner_clears_the_barrier():
    ts = make_learning_scene("move_can", seed=0)
    q = collision_only_trajectory(ts, max_iter=60)
    assert (
        evaluate_trajectory(ts, q).in_collision_pct
        < evaluate_trajectory(ts, ts.straight_line(q.shape[0])).in_collision_pct
    )


def _maxent_reference(scenes, w):
    demos = []
    for s in scenes:
        graph, _ = s.load()
        feats = ArmFeatures(np.load(s.folder / "bins.npy"), DEFAULT_GROUPS).to_csr()
        g = graph.with_features(node_features=feats)
        demos += [hioc.Demonstration(g, p) for p in s.paths]
    return hioc.estimators.maxent.maxent_objective(w, demos)


def test_multi_scene_objective_equals_maxent_over_all_scenes(laptop_scenes):
    scenes = [s for _, _, s in laptop_scenes]
    w = np.random.default_rng(3).uniform(0.5, 1.5, scenes[0].n_features)
    nll, grad = multi_scene_objective(w, scenes, l2=0.1)
    ref_nll, ref_grad = _maxent_reference(scenes, w)
    assert nll == pytest.approx(ref_nll + 0.05 * w @ w, rel=1e-10)
    np.testing.assert_allclose(grad, ref_grad + 0.1 * w, atol=1e-10)


def test_multi_scene_gradient_matches_finite_differences(laptop_scenes):
    scenes = [s for _, _, s in laptop_scenes]
    rng = np.random.default_rng(4)
    w = rng.uniform(0.5, 1.5, scenes[0].n_features)
    _, grad = multi_scene_objective(w, scenes)
    for j in rng.choice(w.size, 5, replace=False):
        e = np.zeros_like(w)
        e[j] = 1e-5
        fd = (
            multi_scene_objective(w + e, scenes)[0] - multi_scene_objective(w - e, scenes)[0]
        ) / 2e-5
        assert grad[j] == pytest.approx(fd, abs=1e-6)


def test_unpenalized_weights_leave_the_l2_term(laptop_scenes):
    scenes = [s for _, _, s in laptop_scenes]
    d = scenes[0].n_features
    w = np.random.default_rng(7).uniform(0.5, 1.5, d)
    mask = np.ones(d, dtype=bool)
    mask[-1] = False
    nll, grad = multi_scene_objective(w, scenes, l2=0.3, penalized=mask)
    ref_nll, ref_grad = _maxent_reference(scenes, w)
    wp = np.where(mask, w, 0.0)
    assert nll == pytest.approx(ref_nll + 0.15 * wp @ wp, rel=1e-10)
    np.testing.assert_allclose(grad, ref_grad + 0.3 * wp, atol=1e-10)
    for j in (0, d - 1):  # a penalised weight and the free constant, by central differences
        e = np.zeros(d)
        e[j] = 1e-5
        up = multi_scene_objective(w + e, scenes, l2=0.3, penalized=mask)[0]
        down = multi_scene_objective(w - e, scenes, l2=0.3, penalized=mask)[0]
        assert grad[j] == pytest.approx((up - down) / 2e-5, abs=1e-6)


def test_strong_l2_with_a_free_constant_gives_the_constant_model(laptop_scenes):
    # With the constant unpenalised, a large l2 pins every other weight near 0 (at most about
    # |gradient| / l2): the fit tends to the constant-feature model, not to zero cost as when every
    # weight is penalised. (Here the constant model's likelihood is flat in its weight, the
    # projected paths being fewest-hop ones, so the likelihoods are compared, not the weights.)
    scenes = [s for _, _, s in laptop_scenes]
    d = scenes[0].n_features
    kw = {"progress": False, "max_iter": 60}
    const = MultiSceneMaxEntIOC(**kw, active=[d - 1]).fit(scenes)
    strong = MultiSceneMaxEntIOC(**kw, l2=100.0, unpenalized=[d - 1]).fit(scenes)
    assert np.abs(strong.weights_[:-1]).max() < 0.01
    assert strong.weights_[-1] > 1.0
    np.testing.assert_allclose(
        strong.log_likelihood(scenes), const.log_likelihood(scenes), atol=0.05
    )


def test_select_l2_scores_every_scene_held_out_once(laptop_scenes):
    scenes = [s for _, _, s in laptop_scenes]
    d = scenes[0].n_features
    kw = {"progress": False, "max_iter": 10, "unpenalized": [d - 1]}
    sel = select_l2(scenes, [10.0, 1.0], n_folds=5, **kw)
    assert sel.n_folds == 3  # at most one fold a scene: leave one scene out
    # The largest strength is fitted first, from the same random start as a fit by hand.
    manual = [
        MultiSceneMaxEntIOC(**kw, l2=10.0)
        .fit(scenes[:i] + scenes[i + 1 :])
        .log_likelihood([scenes[i]])[0]
        for i in range(3)
    ]
    assert sel.mean_loglik[0] == pytest.approx(np.mean(manual), rel=1e-12)
    assert sel.best_l2 == (10.0, 1.0)[int(np.argmax(sel.mean_loglik))]
    with pytest.raises(InvalidDemonstrationError, match="at least two scenes"):
        select_l2(scenes[:1], [1.0], **kw)
    with pytest.raises(InvalidParameterError, match="l2_grid"):
        select_l2(scenes, [-1.0], **kw)


def test_scene_log_likelihood_is_a_log_probability(laptop_scenes):
    _, _, scene = laptop_scenes[0]
    w = np.full(scene.n_features, 1.0)
    _, _, loglik = scene_objective(w, scene)
    assert np.all(loglik < 0)


def test_fit_beats_the_constant_model_on_training_scenes(laptop_scenes):
    scenes = [s for _, _, s in laptop_scenes]
    full = MultiSceneMaxEntIOC(progress=False, max_iter=25, l2=0.01).fit(scenes)
    const = MultiSceneMaxEntIOC(progress=False, max_iter=25, active=[scenes[0].n_features - 1])
    const.fit(scenes)
    assert np.count_nonzero(const.weights_) == 1
    assert full.score(scenes) > const.score(scenes)
    assert full.score(scenes) == pytest.approx(full.log_likelihood(scenes).mean())


def test_plan_paths_gives_trajectories_from_start_to_goal(laptop_scenes):
    ts, _, scene = laptop_scenes[0]
    w = np.random.default_rng(5).uniform(0.5, 1.5, scene.n_features)
    plan = plan_paths(w, scene, ts, n_samples=4, rng=np.random.default_rng(6), upsample=10)
    assert plan.least_cost[0] == scene.start_node and plan.least_cost[-1] == scene.goal_node
    assert plan.least_cost_trajectory.shape == (10 * (len(plan.least_cost) - 1) + 1, 7)
    np.testing.assert_allclose(plan.least_cost_trajectory[0], ts.start)
    np.testing.assert_allclose(plan.least_cost_trajectory[-1], ts.goal)
    assert len(plan.samples) == 4 and plan.accepted == [0, 1, 2, 3]
    # The least-cost path is no more expensive than any sample.
    _graph, cols = scene.load()
    node_cost = w[cols].sum(axis=1)
    assert (
        node_cost[plan.least_cost[1:]].sum()
        <= min(node_cost[p[1:]].sum() for p in plan.samples) + 1e-9
    )
    rejected = plan_paths(w, scene, ts, n_samples=4, rng=np.random.default_rng(6), reject=True)
    assert all(rejected.metrics[i].success for i in rejected.accepted)
    cost = cost_along(w, ts, plan.least_cost_trajectory)
    assert cost.shape == (plan.least_cost_trajectory.shape[0],)


def test_scene_graph_round_trips_through_open(laptop_scenes):
    _, _, scene = laptop_scenes[1]
    again = SceneGraph.open(scene.folder)
    assert again.n_nodes == scene.n_nodes and again.n_edges == scene.n_edges
    assert [p.tolist() for p in again.paths] == [p.tolist() for p in scene.paths]


def test_scene_graph_cache_reopens_and_moves_the_rng_on(laptop_scenes, tmp_path):
    ts, demo, _ = laptop_scenes[0]
    kw = {"n_nodes": 300, "k": 6, "cache": True}
    rng = np.random.default_rng(11)
    first = scene_graph(ts, [demo], tmp_path / "c", rng=rng, **kw)
    after = rng.bit_generator.state
    positions = np.array(first.positions())
    written = (tmp_path / "c" / "meta.json").stat().st_mtime_ns
    rng = np.random.default_rng(11)
    again = scene_graph(ts, [demo], tmp_path / "c", rng=rng, **kw)
    assert rng.bit_generator.state == after  # as if built: later draws are unchanged
    assert (tmp_path / "c" / "meta.json").stat().st_mtime_ns == written  # opened, not rebuilt
    assert [p.tolist() for p in again.paths] == [p.tolist() for p in first.paths]
    # Another random state (or scene, demonstration, size) builds anew.
    other = scene_graph(ts, [demo], tmp_path / "c", rng=np.random.default_rng(12), **kw)
    assert not np.array_equal(np.array(other.positions()), positions)


def test_skip_scene_graph_moves_the_rng_as_a_build_does(laptop_scenes, tmp_path):
    ts, demo, _ = laptop_scenes[0]
    for eps in (0.0, 0.5):
        built, skipped = np.random.default_rng(3), np.random.default_rng(3)
        scene_graph(ts, [demo], tmp_path / "b", n_nodes=400, k=6, knn_eps=eps, rng=built)
        skip_scene_graph(ts, n_nodes=400, k=6, knn_eps=eps, rng=skipped)
        assert skipped.bit_generator.state == built.bit_generator.state
        assert skipped.random() == built.random()


@pytest.mark.parametrize("cache", [False, True])
def test_scene_graphs_built_on_an_executor_are_the_serial_ones(laptop_scenes, tmp_path, cache):
    scenes = [ts for ts, _, _ in laptop_scenes]
    demos = [d for _, d, _ in laptop_scenes]
    kw = {"n_nodes": 300, "k": 6, "cache": cache}
    serial_rng, pooled_rng = np.random.default_rng(8), np.random.default_rng(8)
    serial = build_scene_graphs("laptop", scenes, demos, tmp_path / "a", serial_rng, **kw)
    with ThreadPoolExecutor(2) as pool:
        pooled = build_scene_graphs("laptop", scenes, demos, tmp_path / "b", pooled_rng,
                                    executor=pool, **kw)  # fmt: skip
    assert pooled_rng.bit_generator.state == serial_rng.bit_generator.state
    for a, b in zip(serial, pooled, strict=True):
        ga, _ = a.load()
        gb, _ = b.load()
        np.testing.assert_array_equal(ga.indptr, gb.indptr)
        np.testing.assert_array_equal(ga.heads, gb.heads)
        np.testing.assert_array_equal(np.asarray(a.positions()), np.asarray(b.positions()))
        assert [p.tolist() for p in a.paths] == [p.tolist() for p in b.paths]


def test_demonstrations_made_on_an_executor_are_the_serial_ones():
    serial_rng, pooled_rng = np.random.default_rng(4), np.random.default_rng(4)
    scenes, serial = make_demonstrations("move_can", 3, serial_rng, demo_iter=3)
    with ThreadPoolExecutor(2) as pool:
        own, pooled = make_demonstrations("move_can", 3, pooled_rng, demo_iter=3, executor=pool)
    assert pooled_rng.bit_generator.state == serial_rng.bit_generator.state
    for a, b, ts in zip(serial, pooled, own, strict=True):
        np.testing.assert_array_equal(a.q, b.q)
        assert a.user == b.user and b.task_scene is ts  # tied to the caller's scene, not a copy
    with pytest.raises(InvalidParameterError, match=r"two \(n_modes, 7\) draws"):
        demonstrate_from(scenes[0], USERS[0], (np.zeros((4, 7)), np.zeros((3, 7))))


def test_loaded_scene_has_the_graphs_own_reverse(laptop_scenes):
    _, _, scene = laptop_scenes[0]
    graph, _ = scene.load()
    assert "reverse" in graph.__dict__  # handed over from the folder, not sorted on first use
    cached = graph.reverse
    assert not cached[1].flags.writeable
    ones = np.ones((scene.n_nodes, 1))
    fresh = hioc.Graph(
        np.asarray(graph.indptr), np.asarray(graph.heads), node_features=ones
    ).reverse
    for a, b in zip(cached, fresh, strict=True):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)


def test_loaded_scene_has_the_goals_own_layout_and_the_same_objective(
    laptop_scenes, tmp_path, monkeypatch
):
    # The sweep layout read from the scene folder equals the one built from the graph, and the
    # scene objective with it is bit-identical to the objective of a folder without the cache.
    _, _, scene = laptop_scenes[0]
    graph, _ = scene.load()
    with monkeypatch.context() as m:  # read from the folder, not built again
        m.setattr(GoalLayout, "__init__", lambda *a: pytest.fail("the layout was built again"))
        cached = goal_layout(graph, scene.goal_node)
    assert not cached.heads.flags.writeable
    ones = np.ones((scene.n_nodes, 1))
    bare = hioc.Graph(np.asarray(graph.indptr), np.asarray(graph.heads), node_features=ones)
    fresh = GoalLayout(bare, scene.goal_node).arrays()
    for name, arr in cached.arrays().items():
        assert arr.dtype == fresh[name].dtype, name
        np.testing.assert_array_equal(arr, fresh[name], err_msg=name)
    old = tmp_path / "old"
    shutil.copytree(scene.folder, old)
    for f in old.glob("layout_*.npy"):
        f.unlink()
    w = np.random.default_rng(3).uniform(0.1, 1.0, scene.n_features)
    v_old, g_old, _ = scene_objective(w, SceneGraph.open(old))
    v_new, g_new, _ = scene_objective(w, scene)
    assert v_old == v_new
    np.testing.assert_array_equal(g_old, g_new)
    SceneGraph.open(old).cache_reverse()  # an old folder gains the cache
    assert sorted(f.name for f in old.glob("layout_*.npy")) == sorted(
        f.name for f in scene.folder.glob("layout_*.npy")
    )
    with pytest.raises(InvalidParameterError, match="do not form the layout of goal"):
        GoalLayout.from_arrays(bare, scene.start_node, cached.arrays())


# ----------------------------------------------------------------------------------- bad input
def test_demonstration_from_another_scene_is_refused(laptop_scenes, tmp_path):
    _ts0, demo0, _ = laptop_scenes[0]
    ts1, _, _ = laptop_scenes[1]
    with pytest.raises(InvalidDemonstrationError, match="another scene"):
        scene_graph(ts1, [demo0], tmp_path / "x", n_nodes=500, k=5, rng=np.random.default_rng(0))


def test_trajectory_records_are_accepted_with_their_scene(laptop_scenes):
    ts0, demo0, _ = laptop_scenes[0]
    ts1, _, _ = laptop_scenes[1]
    traj = demo0.to_trajectory()
    assert isinstance(traj, hioc.Trajectory) and traj.scene is ts0
    np.testing.assert_array_equal(check_demonstration(traj, ts0), demo0.q)
    with pytest.raises(InvalidDemonstrationError, match="another scene"):
        check_demonstration(traj, ts1)
    with pytest.raises(InvalidDemonstrationError, match="without its TaskScene"):
        check_demonstration(hioc.Trajectory(traj.times, demo0.q), ts0)


def test_trajectory_outside_joint_limits_is_refused(laptop_scenes):
    ts, demo, _ = laptop_scenes[0]
    q = demo.q.copy()
    q[5, 2] = ts.arm.upper[2] + 0.3
    with pytest.raises(InvalidDemonstrationError, match="joint 2 is"):
        check_demonstration(ArmDemonstration(ts, q), ts)


def test_scene_with_start_in_collision_is_refused():
    ts = make_learning_scene("laptop", seed=0)
    hand = hioc.worlds.arm.forward_kinematics(ts.arm, ts.start)[0, -1, :3, 3]
    box = Box(hand, np.array([0.1, 0.1, 0.1]), name="on the hand")
    scene = ts.scene.with_objects((*ts.scene.objects, box))
    with pytest.raises(InvalidParameterError, match=r"start configuration .* is in collision"):
        TaskScene(ts.task, scene, ts.start, ts.goal)
    with pytest.raises(InvalidParameterError, match=r"distance .* is -?\d+\.\d{4} m"):
        TaskScene(ts.task, scene, ts.start, ts.goal)


def test_scene_with_goal_in_collision_is_refused():
    ts = make_learning_scene("laptop", seed=0)
    hand = hioc.worlds.arm.forward_kinematics(ts.arm, ts.goal)[0, -1, :3, 3]
    box = Box(hand, np.array([0.1, 0.1, 0.1]), name="on the hand")
    scene = ts.scene.with_objects((*ts.scene.objects, box))
    with pytest.raises(InvalidParameterError, match=r"goal configuration .* is in collision"):
        TaskScene(ts.task, scene, ts.start, ts.goal)


def test_empty_training_set_is_refused(laptop_scenes, tmp_path):
    with pytest.raises(InvalidDemonstrationError, match="got 0 scenes holding none"):
        MultiSceneMaxEntIOC(progress=False).fit([])
    # Scenes without demonstrations (test scenes) are no training set either.
    ts, _, _ = laptop_scenes[0]
    bare = scene_graph(ts, [], tmp_path / "bare", n_nodes=300, k=6, rng=np.random.default_rng(0))
    with pytest.raises(InvalidDemonstrationError, match="got 1 scenes holding none"):
        MultiSceneMaxEntIOC(progress=False).fit([bare])
    with pytest.raises(HiocError):
        multi_scene_objective(np.ones(100), [])
