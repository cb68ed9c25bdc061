"""The verified distance (verify.loop_distance): of two frames of one place that both fit, the
one the registration puts nearer ranks first unless the weight is 0; in the offline search,
the loop detector and from an eval section; and the opt-in rejection of registrations free
to slide along a straight street (verify.horizontal_constraint)."""

import ml_collections
import numpy as np
import pytest

from configs.default import get_config
from lcpr_jax.data.verify_cache import downsample_with_normals
from lcpr_jax.errors import ConfigError
from lcpr_jax.evaluation import verify
from lcpr_jax.evaluation.loop_detector import LoopDetector
from lcpr_jax.evaluation.loop_rows import verify_options
from lcpr_jax.evaluation.verified_search import ScanIndex, verify_neighbours
from lcpr_jax.retrieval.search import Neighbours
from tests.evaluation.scenes import seen_from, street_scene
from tests.evaluation.test_verified_search import _scans
from tests.evaluation.toy import ToyNet


def _at(x: float) -> np.ndarray:
    pose = np.eye(4)
    pose[0, 3] = x
    return pose


def _two_frames_of_one_place():
    """(query cloud, [cloud 3 m away, cloud 0.5 m away cropped to 30 m], their poses): the
    farther frame fits the query better (0.86 against 0.81), the nearer one is nearer."""
    world = street_scene(0)
    near = seen_from(world, _at(0.5), 51)
    near = near[np.hypot(near[:, 0], near[:, 1]) < 30.0]
    return seen_from(world, np.eye(4), 52), [seen_from(world, _at(3.0), 50), near]


def test_loop_distance_adds_the_registered_translation():
    T = np.eye(4)
    T[:3, 3] = 3.0, 4.0, 0.0
    assert verify.loop_distance(0.7, T, 0.0) == pytest.approx(0.3)
    assert verify.loop_distance(0.7, T, 0.1) == pytest.approx(0.3 + 0.5)
    assert verify.loop_distance(0.7, np.eye(4)) == pytest.approx(0.3)


def test_verified_search_prefers_the_nearer_of_two_fitting_frames():
    query, db_clouds = _two_frames_of_one_place()
    queries = ScanIndex([_scans([query], [np.eye(4)])])
    database = ScanIndex([_scans(db_clouds, [_at(3.0), _at(0.5)])])
    nb = Neighbours(np.array([[0, 1]]), np.array([[0.1, 0.2]]), np.array([2]))

    def search(weight):
        return verify_neighbours(
            nb, queries, database, 2, 0.3, stop_fitness=None, translation_weight=weight
        )

    by_fitness, ranked = search(0.0), search(verify.DEFAULT_TRANSLATION_WEIGHT)
    # Both accepted either way; weight 0 keeps the better fit (3 m away) first.
    assert np.isfinite(by_fitness.neighbours.distances[0]).all()
    assert list(by_fitness.neighbours.indices[0]) == [0, 1]
    assert list(ranked.neighbours.indices[0]) == [1, 0]
    assert ranked.fitness[0] < by_fitness.fitness[0]
    np.testing.assert_allclose(ranked.transforms[0][:3, 3], [-0.5, 0, 0], atol=0.05)
    assert ranked.neighbours.distances[0, 0] == pytest.approx(
        verify.loop_distance(ranked.fitness[0], ranked.transforms[0])
    )
    assert ranked.neighbours.distances[0, 0] < ranked.neighbours.distances[0, 1]


def test_loop_detector_returns_the_nearer_frame():
    query, db_clouds = _two_frames_of_one_place()
    config = get_config("tiny")
    descs = np.array([[0.0, 0.0], [0.0, 0.1], [0.0, 0.0]], np.float32)  # the far frame first

    def match(weight):
        det = LoopDetector(
            ToyNet(),
            None,
            config.data,
            min_gap=1,
            verify_top_k=2,
            stop_fitness=None,
            translation_weight=weight,
        )
        loops = [det.add_descriptor(d, c) for d, c in zip(descs, [*db_clouds, query], strict=True)]
        return loops[2].match

    assert match(0.0) == 0
    assert match(verify.DEFAULT_TRANSLATION_WEIGHT) == 1


def test_eval_section_weight_default_off_and_bad_value():
    e = ml_collections.ConfigDict({"verify_top_k": 3})  # a run saved before the key existed
    assert verify_options(e)["translation_weight"] == verify.DEFAULT_TRANSLATION_WEIGHT
    assert get_config().eval.verify_translation_weight == verify.DEFAULT_TRANSLATION_WEIGHT
    e.verify_translation_weight = 0.0
    assert verify_options(e)["translation_weight"] == 0.0
    e.verify_translation_weight = -0.1
    with pytest.raises(ConfigError, match="verify_translation_weight=-0.1"):
        verify_options(e)


def _corridor(seed: int) -> np.ndarray:
    """World points of a straight street: ground and two long walls along x, nothing across."""
    rng = np.random.default_rng(seed)
    ground = np.c_[rng.uniform(-60, 60, (12000, 2)) * [1, 0.1], np.full(12000, -1.7)]
    walls = [
        np.c_[rng.uniform(-60, 60, 6000), np.full(6000, side), rng.uniform(-1.7, 4, 6000)]
        for side in (-6.0, 6.0)
    ]
    return np.concatenate([ground, *walls])


def test_horizontal_constraint_rejects_a_registration_free_to_slide():
    def prepared(world, pose, seed):
        return verify.prepare(
            downsample_with_normals(seen_from(world, pose, seed), verify.DEFAULT_VOXEL)
        )

    street = prepared(street_scene(0), np.eye(4), 1), prepared(street_scene(0), _at(1.0), 2)
    corridor = prepared(_corridor(3), np.eye(4), 4), prepared(_corridor(3), _at(1.0), 5)
    kept = verify.register(*street, min_fitness=0.3, min_constraint=0.03)
    plain = verify.register(*street, min_fitness=0.3)
    assert kept.constraint > 0.05 and kept.fitness == plain.fitness >= 0.3
    assert np.isnan(plain.constraint)  # not computed unless asked
    slid = verify.register(*corridor, min_fitness=0.3)
    assert slid.fitness >= 0.3  # the walls fit wherever along the street
    assert verify.horizontal_constraint(*corridor, slid.T_candidate_query) < 0.01
    cut = verify.register(*corridor, min_fitness=0.3, min_constraint=0.03)
    assert cut.fitness == 0.0 and cut.constraint < 0.01
    e = ml_collections.ConfigDict({"verify_min_constraint": 0.03})
    assert verify_options(e)["min_constraint"] == 0.03
    assert verify_options(ml_collections.ConfigDict({}))["min_constraint"] is None
