"""Input checks of the arm world: bad arrays give hioc errors naming the argument and its shape.

Every public function of :mod:`hioc.worlds.arm` that takes configurations, positions, frames or
trajectories must refuse non-numeric input (strings, ragged lists, booleans, complex numbers, None)
with an :class:`~hioc.errors.InvalidParameterError` (an :class:`~hioc.errors.InvalidDemonstrationError`
for trajectories), never a raw numpy ``ValueError`` or ``TypeError``, and non-finite values with
one as well, never a silent NaN.
"""

from __future__ import annotations

import numpy as np
import pytest

from hioc.errors import InvalidDemonstrationError, InvalidParameterError
from hioc.worlds.arm import (
    DEFAULT_GROUPS,
    Arm,
    ArmFeatures,
    Box,
    HistogramGroup,
    Scene,
    TaskScene,
    arm_features,
    arm_quantities,
    clearance,
    evaluate_trajectory,
    forward_kinematics,
    get_arm,
    interpolate,
    inverse_kinematics,
    jacobian,
    make_task_scene,
    scene_distances,
    self_distances,
    sphere_box_distances,
    sphere_centers,
    summarize,
    wam,
)
from hioc.worlds.arm.features import bin_quantities

NON_NUMERIC = {
    "strings": ["a"] * 7,
    "ragged": [[0.0] * 7, [0.0] * 6],
    "booleans": [True] * 7,
    "complex": [1j] * 7,
    "none": None,
    "dict": {"q": 0.0},
}


@pytest.fixture(scope="module")
def task_scene():
    return make_task_scene("approach_right", "wam", seed=3)


def _q_calls(ts):
    arm, scene = ts.arm, ts.scene
    return {
        "forward_kinematics": lambda q: forward_kinematics(arm, q),
        "jacobian": lambda q: jacobian(arm, q),
        "check_configurations": lambda q: arm.check_configurations(q, "q"),
        "clearance": lambda q: clearance(scene, q),
        "arm_features": lambda q: arm_features(scene, q),
        "arm_quantities": lambda q: arm_quantities(scene, q),
        "arm_features start": lambda q: arm_features(scene, np.zeros(7), start=q),
        "inverse_kinematics q0": lambda q: inverse_kinematics(arm, [0.5, 0, 0.3], q0=q),
    }


@pytest.mark.parametrize("kind", NON_NUMERIC)
def test_configurations_must_be_numbers(task_scene, kind):
    # Before: a raw ValueError "could not convert string to float: 'a'" (or TypeError for None).
    for call, fn in _q_calls(task_scene).items():
        if kind == "none" and call in ("arm_features start", "inverse_kinematics q0"):
            continue  # None is their documented default
        name = "start" if call == "arm_features start" else "q0" if "q0" in call else "q"
        with pytest.raises(
            InvalidParameterError,
            match=rf"^{name} for arm 'wam' must be an array of numbers of shape \(7,\) or \(B, 7\)",
        ):
            fn(NON_NUMERIC[kind])


@pytest.mark.parametrize("kind", ["strings", "ragged", "booleans", "none"])
def test_ik_targets_must_be_numbers(kind):
    arm = wam()
    bad = {"strings": ["a"] * 3, "ragged": [[0.5, 0, 0.3], [0.5]], "booleans": [True] * 3}
    value = bad.get(kind)
    with pytest.raises(InvalidParameterError, match=r"^positions .* shape \(3,\) or \(B, 3\)"):
        inverse_kinematics(arm, value)
    if value is None:
        return  # None is the default of axes and rotations
    with pytest.raises(InvalidParameterError, match=r"^axes .* shape \(3,\) or \(1, 3\)"):
        inverse_kinematics(arm, [0.5, 0, 0.3], axes=value)
    with pytest.raises(InvalidParameterError, match=r"^rotations .* shape \(3, 3\) or \(1, 3, 3\)"):
        inverse_kinematics(arm, [0.5, 0, 0.3], rotations=value)


def test_ik_refuses_non_finite_targets_and_bad_rng():
    arm = wam()
    with pytest.raises(InvalidParameterError, match=r"^positions .* NaN or inf"):
        inverse_kinematics(arm, [np.nan, 0.0, 0.3])
    with pytest.raises(InvalidParameterError, match=r"^axes .* NaN or inf"):
        inverse_kinematics(arm, [0.5, 0, 0.3], axes=[0.0, np.inf, 1.0])
    with pytest.raises(InvalidParameterError, match=r"'rng' parameter of inverse_kinematics"):
        inverse_kinematics(arm, [0.5, 0, 0.3], rng=0)


@pytest.mark.parametrize("kind", ["strings", "ragged", "booleans", "none"])
def test_trajectories_must_be_numbers(task_scene, kind):
    bad = {
        "strings": [["a"] * 7] * 3,
        "ragged": [[0.0] * 7, [0.0] * 6],
        "booleans": [[True] * 7] * 3,
    }
    value = bad.get(kind)
    with pytest.raises(
        InvalidDemonstrationError,
        match=r"^trajectory must be an array of numbers of shape \(T, 7\)",
    ):
        evaluate_trajectory(task_scene, value)
    with pytest.raises(
        InvalidDemonstrationError, match=r"^waypoints must be an array of numbers of shape \(T, n"
    ):
        interpolate(value, 5)


def test_frames_and_sphere_helpers_are_checked(task_scene):
    arm, scene = task_scene.arm, task_scene.scene
    frames = forward_kinematics(arm, np.zeros((2, 7)))
    for fn in (lambda f: sphere_centers(arm, f), lambda f: scene_distances(scene, f)):
        with pytest.raises(InvalidParameterError, match=r"^frames .* shape \(B, 8, 4, 4\)"):
            fn([["a"]])
        with pytest.raises(InvalidParameterError, match=r"^frames .* got shape \(2, 7, 4, 4\)"):
            fn(frames[:, 1:])
        bad = frames.copy()
        bad[1, 3, 0, 3] = np.nan
        with pytest.raises(InvalidParameterError, match=r"^frames .* NaN or inf"):
            fn(bad)
    centers = sphere_centers(arm, frames)
    with pytest.raises(InvalidParameterError, match=r"^centers .* shape \(B, 24, 3\)"):
        self_distances(arm, centers[:, :3])
    with pytest.raises(InvalidParameterError, match=r"^centers .* NaN or inf"):
        self_distances(arm, np.where(centers > 0.2, np.nan, centers))
    box_c, box_h, box_r = scene.box_arrays
    with pytest.raises(InvalidParameterError, match=r"^radii .* shape \(24,\)"):
        sphere_box_distances(centers, arm.sphere_radii[:3], box_c, box_h, box_r)
    with pytest.raises(
        InvalidParameterError, match=r"^box_halves .* shape \(5, 3\); got shape \(5, 2\)"
    ):
        sphere_box_distances(centers, arm.sphere_radii, box_c, box_h[:, :2], box_r)
    with pytest.raises(InvalidParameterError, match=r"^centers .* numbers"):
        sphere_box_distances("x", arm.sphere_radii, box_c, box_h, box_r)
    # The checked helpers still agree with the compiled scene kernel (its collision column).
    sd = sphere_box_distances(centers, arm.sphere_radii, box_c, box_h, box_r)
    both = np.minimum(sd.min(axis=(1, 2)), self_distances(arm, centers).min(axis=1))
    np.testing.assert_allclose(both, scene_distances(scene, frames)[:, -1], rtol=0, atol=1e-12)


# ---------------------------------------------------------------------- the Arm record and IK options
_PLANAR = {
    "name": "planar",
    "dh": [[0.3, 0, 0, 0], [0.2, 0, 0, 0]],
    "convention": "standard",
    "lower": [-3, -3],
    "upper": [3, 3],
    "sphere_frames": [3],
    "sphere_centers": [[0, 0, 0]],
    "sphere_radii": [0.02],
}


@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"dh": [["a"] * 4] * 2}, r"^The 'dh' table of Arm 'planar' must be an array of numbers"),
        ({"ee_spheres_from": "x"}, r"'ee_spheres_from' parameter of Arm 'planar' must be an int"),
        # Before: silently truncated to 2, or every sphere counted as the hand.
        ({"ee_spheres_from": 2.7}, r"'ee_spheres_from' .* an int in \[0, 3\] or None\. Got 2\.7"),
        ({"ee_spheres_from": -5}, r"'ee_spheres_from' .* an int in \[0, 3\] or None\. Got -5"),
        ({"elbow_frame": True}, r"'elbow_frame' of Arm 'planar' must be a link index in 1\.\.2"),
        ({"name": 3}, r"'name' parameter of Arm must be a str\. Got 3"),
    ],
)
def test_arm_definition_checks(over, match):
    with pytest.raises(InvalidParameterError, match=match):
        Arm(**{**_PLANAR, **over})


def test_functions_taking_an_arm_refuse_other_objects():
    for fn in (
        lambda: forward_kinematics("wam", np.zeros(7)),
        lambda: jacobian("wam", np.zeros(7)),
        lambda: sphere_centers("wam", np.zeros((1, 8, 4, 4))),
        lambda: inverse_kinematics("wam", [0.5, 0.0, 0.3]),
    ):
        with pytest.raises(InvalidParameterError, match=r"needs an Arm; got str.*get_arm\('wam'\)"):
            fn()
    with pytest.raises(InvalidParameterError, match=r"Unknown arm \[\]; choose one of 'wam'"):
        get_arm([])


def test_ik_initial_guess_and_damping_are_checked():
    arm = wam()
    # Before: a raw numpy broadcast ValueError.
    with pytest.raises(InvalidParameterError, match=r"^q0 .* one per target: \(7,\) or \(2, 7\)"):
        inverse_kinematics(arm, [[0.5, 0, 0.3]] * 2, q0=np.zeros((3, 7)))
    # Before: an infinite damping turned every step into NaN and blamed the joint angles.
    with pytest.raises(InvalidParameterError, match=r"'damping' parameter .* Got inf instead"):
        inverse_kinematics(arm, [0.5, 0, 0.3], damping=float("inf"))


# ---------------------------------------------------------------------- boxes and scenes
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"center": ["a"] * 3}, r"^The 'center' of Box 'box' must be an array of numbers .*\(3,\)"),
        ({"size": ["a"] * 3}, r"^The 'size' of Box 'box' must be an array of numbers"),
        ({"size": [True] * 3}, r"^The 'size' of Box 'box' must be an array of numbers"),
        ({"yaw": "a"}, r"'yaw' parameter of Box 'box' must be a float\. Got 'a'"),
        ({"yaw": None}, r"'yaw' parameter of Box 'box' must be a float\. Got None"),
        ({"yaw": np.nan}, r"'yaw' of Box 'box' must be finite"),
        ({"electronic": "no"}, r"'electronic' parameter of Box 'box' must be a bool\. Got 'no'"),
    ],
)
def test_box_checks(kwargs, match):
    args = {"center": [0.5, 0.0, 0.1], "size": [0.1, 0.1, 0.1], **kwargs}
    with pytest.raises(InvalidParameterError, match=match):
        Box(**args)


def test_scene_checks():
    arm = wam()
    objects = (Box([0.5, 0.0, 0.1], [0.1] * 3), Box([0.5, 0.3, 0.1], [0.1] * 3))
    # Before: True was taken for object 1.
    with pytest.raises(InvalidParameterError, match=r"'target' parameter of Scene .* got True"):
        Scene(arm, objects, target=True)
    # Before: accepted, then an AttributeError in the distance kernels.
    with pytest.raises(InvalidParameterError, match=r"'table' of Scene must be a Box; got int"):
        Scene(arm, objects, table=3)
    with pytest.raises(InvalidParameterError, match=r"'objects' of Scene must be a non-empty seq"):
        Scene(arm, 3)


# ---------------------------------------------------------------------- histogram features
@pytest.mark.parametrize(
    ("edges", "match"),
    [
        (("a",), r"edges of HistogramGroup 'elbow_clearance' must be finite numbers; got \('a',\)"),
        (None, r"edges of HistogramGroup 'elbow_clearance' must be finite numbers; got None"),
        # Before: accepted; a NaN edge makes searchsorted put values in the wrong bins silently.
        ((0.1, np.nan, 0.3), r"must be finite numbers; got \(0\.1, nan, 0\.3\)"),
        ((0.1, np.inf), r"must be finite numbers"),
    ],
)
def test_histogram_edges_must_be_finite_numbers(edges, match):
    with pytest.raises(InvalidParameterError, match=match):
        HistogramGroup("elbow_clearance", edges)


def test_feature_layout_and_weights_are_checked(task_scene):
    scene = task_scene.scene
    for groups in (("x",), ()):
        with pytest.raises(InvalidParameterError, match=r"groups must be a non-empty sequence of "):
            arm_features(scene, np.zeros((2, 7)), groups=groups)
    with pytest.raises(InvalidParameterError, match=r"ArmFeatures.groups must be a non-empty"):
        ArmFeatures(np.zeros((1, 1), np.uint8), ("x",))
    with pytest.raises(InvalidParameterError, match=r"quantities lack 'min_obstacle_distance'"):
        bin_quantities({}, DEFAULT_GROUPS)
    feats = arm_features(scene, np.zeros((2, 7)))
    with pytest.raises(InvalidParameterError, match=r"^weights must be an array of numbers"):
        feats.costs(["a"] * 100)
    # Before: NaN costs came back silently.
    with pytest.raises(
        InvalidParameterError, match=r"^weights hold NaN or inf \(first at 3, feature 'min_obst"
    ):
        feats.costs(np.where(np.arange(100) == 3, np.nan, 1.0))


# ---------------------------------------------------------------------- tasks and their metrics
def test_task_scene_checks(task_scene):
    ts = task_scene
    with pytest.raises(
        InvalidParameterError, match=r"'task' of TaskScene must be a Task .*got str"
    ):
        TaskScene("laptop", ts.scene, ts.start, ts.goal)
    with pytest.raises(
        InvalidParameterError, match=r"'scene' of TaskScene must be a Scene; got str"
    ):
        TaskScene(ts.task, "scene", ts.start, ts.goal)
    for margin in (np.nan, "a", -0.1):
        with pytest.raises(InvalidParameterError, match=r"'margin' parameter of TaskScene must be"):
            TaskScene(ts.task, ts.scene, ts.start, ts.goal, margin=margin)
    # As in sample_roadmap: a task whose goal is its start has nothing to learn or plan.
    with pytest.raises(InvalidParameterError, match=r"start and goal of task 'approach_right' are"):
        TaskScene(ts.task, ts.scene, ts.start, ts.start)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"seed": -1}, r"'seed' parameter of make_task_scene must be an int in \[0, inf\) or None"),
        ({"seed": 1.5}, r"'seed' parameter of make_task_scene .* Got 1\.5 instead"),
        ({"seed": "a"}, r"'seed' parameter of make_task_scene .* Got 'a' instead"),
        ({"rng": 3}, r"'rng' parameter of make_task_scene must be a numpy.random.Generator"),
    ],
)
def test_make_task_scene_seed_and_rng(kwargs, match):
    # Before: raw numpy ValueError/TypeError, or an AttributeError deep in the generator.
    with pytest.raises(InvalidParameterError, match=match):
        make_task_scene("laptop", **kwargs)


def test_evaluate_and_summarize_check_their_inputs(task_scene):
    traj = task_scene.straight_line(5)
    with pytest.raises(InvalidParameterError, match=r"needs a TaskScene .*; got str"):
        evaluate_trajectory("scene", traj)
    with pytest.raises(InvalidParameterError, match=r"'reference' .* TrajectoryMetrics or None"):
        evaluate_trajectory(task_scene, traj, reference="human")
    m = evaluate_trajectory(task_scene, traj)
    # Any iterable of metrics, a generator too (was a raw TypeError on len()).
    assert summarize(x for x in [m, m]) == summarize([m, m])
    with pytest.raises(InvalidParameterError, match=r"non-empty sequence of TrajectoryMetrics"):
        summarize(x for x in [])
    with pytest.raises(InvalidParameterError, match=r"non-empty sequence of TrajectoryMetrics"):
        summarize(3)


def test_start_configuration_is_one_configuration(task_scene):
    ts = task_scene
    two = np.stack([ts.start, ts.goal])
    # Before: the first row was taken silently.
    with pytest.raises(InvalidParameterError, match=r"^start for arm 'wam' must be one config"):
        arm_features(ts.scene, np.zeros((2, 7)), start=two)
    with pytest.raises(InvalidParameterError, match=r"^start for arm 'wam' must be one config"):
        TaskScene(ts.task, ts.scene, two, ts.goal)
    # A (1, n) row is one configuration, as before.
    a = arm_features(ts.scene, np.zeros((2, 7)), start=ts.start[None]).bins
    np.testing.assert_array_equal(a, arm_features(ts.scene, np.zeros((2, 7)), start=ts.start).bins)
