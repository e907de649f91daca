"""Invariants of the histogram features: one bin per group, shapes, agreement with quantities."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import hioc
from hioc.errors import InvalidParameterError
from hioc.worlds.arm import (
    DEFAULT_GROUPS,
    ArmFeatures,
    Box,
    HistogramGroup,
    Scene,
    arm_features,
    arm_quantities,
    forward_kinematics,
    inverse_kinematics,
    wam,
)
from hioc.worlds.arm.features import QUANTITIES


@pytest.fixture(scope="module")
def scene() -> Scene:
    objects = (
        Box(np.array([0.55, 0.0, 0.1]), np.array([0.08, 0.08, 0.2]), 0.3, name="target"),
        Box(np.array([0.5, 0.35, 0.0125]), np.array([0.33, 0.23, 0.025]), 0.1, electronic=True),
        Box(np.array([0.7, -0.3, 0.1]), np.array([0.15, 0.1, 0.2]), -0.7),
    )
    return Scene(wam(), objects, target=0)


@pytest.fixture(scope="module")
def configs() -> np.ndarray:
    arm = wam()
    return np.random.default_rng(0).uniform(arm.lower, arm.upper, size=(3000, 7))


def test_default_layout_has_about_100_features():
    assert sum(g.n_bins for g in DEFAULT_GROUPS) == 100
    assert {g.quantity for g in DEFAULT_GROUPS} == set(QUANTITIES)


def test_exactly_one_active_bin_per_group(scene, configs):
    f = arm_features(scene, configs, start=configs[0])
    assert f.bins.shape == (3000, len(DEFAULT_GROUPS)) and f.bins.dtype == np.uint8
    m = f.to_csr()
    assert m.shape == (3000, 100) and sp.isspmatrix_csr(m)
    dense = m.toarray()
    assert set(np.unique(dense)) <= {0.0, 1.0}
    for g, (lo, hi) in enumerate(zip(f.offsets[:-1], f.offsets[1:], strict=True)):
        np.testing.assert_array_equal(dense[:, lo:hi].sum(axis=1), 1.0)
        np.testing.assert_array_equal(dense[:, lo:hi].argmax(axis=1), f.bins[:, g])
    assert len(f.names) == f.n_features == 100


def test_bins_follow_the_quantities(scene, configs):
    quantities = arm_quantities(scene, configs, start=configs[0])
    f = arm_features(scene, configs, start=configs[0])
    for g, group in enumerate(f.groups):
        x = quantities[group.quantity]
        lo = np.array([-np.inf, *group.edges])[f.bins[:, g]]
        hi = np.array([*group.edges, np.inf])[f.bins[:, g]]
        assert np.all((lo <= x) & (x < hi)), group.quantity


def test_every_group_is_used_by_random_configurations(scene, configs):
    f = arm_features(scene, configs, start=configs[0])
    seen = [np.unique(f.bins[:, g]).size for g in range(len(f.groups))]
    assert all(s >= 2 for s, g in zip(seen, f.groups, strict=True) if g.quantity != "constant")


def test_chunking_does_not_change_the_result(scene, configs):
    a = arm_features(scene, configs, chunk_size=4096).bins
    b = arm_features(scene, configs, chunk_size=333).bins
    np.testing.assert_array_equal(a, b)


def test_quantities_have_known_values_at_zero(scene):
    q = np.zeros(7)
    quantities = arm_quantities(scene, q, start=q)
    frames = forward_kinematics(scene.arm, q)[0]
    assert quantities["normal_deviation"][0] == pytest.approx(180.0)  # tool axis points up
    assert quantities["elbow_clearance"][0] == pytest.approx(frames[2, 2, 3])
    assert quantities["joint6_change"][0] == 0 and quantities["constant"][0] == 1
    assert quantities["right_of_target"][0] == 0  # y = 0 = target's y is not "right of"
    t = scene.target_box.center
    np.testing.assert_allclose(
        [quantities[k][0] for k in ("target_dx", "target_dy", "target_dz")], frames[-1, :3, 3] - t
    )


def test_hand_above_the_laptop_is_flagged(scene):
    arm = scene.arm
    laptop = scene.objects[1]
    ik = inverse_kinematics(
        arm, laptop.center + np.array([0, 0, 0.15]), axes=[0, 0, -1], rng=np.random.default_rng(0)
    )
    quantities = arm_quantities(scene, ik.q)
    assert quantities["above_electronic"][0] == 1 and quantities["above_other"][0] == 0
    assert quantities["normal_deviation"][0] < 0.1


def test_costs_and_graph_node_features(scene, configs):
    f = arm_features(scene, configs[:50])
    w = np.random.default_rng(1).uniform(0.1, 1.0, f.n_features)
    np.testing.assert_allclose(f.costs(w), f.to_csr() @ w)
    tails = np.arange(49)
    graph = hioc.Graph.from_edges(50, tails, tails + 1, node_features=f.to_csr())
    assert graph.n_features == 100


def test_compact_storage_is_13_to_16_bytes_a_node(scene, configs):
    f = arm_features(scene, configs)
    assert f.bins.nbytes == configs.shape[0] * len(DEFAULT_GROUPS)


def test_feature_errors_name_the_problem(scene):
    with pytest.raises(InvalidParameterError, match=r"q for arm 'wam' must have shape \(7,\)"):
        arm_features(scene, np.zeros((4, 6)))
    with pytest.raises(InvalidParameterError, match="NaN or inf"):
        arm_features(scene, np.full((2, 7), np.nan))
    with pytest.raises(InvalidParameterError, match="'chunk_size' parameter of arm_features"):
        arm_features(scene, np.zeros((2, 7)), chunk_size=0)
    with pytest.raises(InvalidParameterError, match="upright must be a unit 3-vector"):
        arm_quantities(scene, np.zeros(7), upright=[0, 0, 2])
    with pytest.raises(InvalidParameterError, match="Unknown quantity"):
        HistogramGroup("speed", (1.0,))
    with pytest.raises(InvalidParameterError, match="strictly increasing"):
        HistogramGroup("elbow_clearance", (0.2, 0.1))
    with pytest.raises(InvalidParameterError, match="uint8 array of shape"):
        ArmFeatures(np.zeros((3, 2), dtype=np.int64), DEFAULT_GROUPS[:2])
    with pytest.raises(InvalidParameterError, match="holds bin 5 for group 'right_of_target'"):
        ArmFeatures(np.full((1, 1), 5, dtype=np.uint8), (DEFAULT_GROUPS[12],))
    with pytest.raises(InvalidParameterError, match=r"weights must have shape \(100,\)"):
        arm_features(scene, np.zeros((2, 7))).costs(np.ones(3))
