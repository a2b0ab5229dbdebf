"""Metric functions against hand-computed values (definitions in docs/metrics.md)."""

import numpy as np
import ot
import pytest

from deform_env.formations import FormationLibrary, rotate
from deform_env.metrics import (
    convergence_time,
    formation_distance_error,
    label_free,
    normalized_laplacian,
    procrustes_se2_error,
    procrustes_sim_error,
    similarity_error,
    time_average,
    translation_rms_error,
    wilson_interval,
)

LIB = FormationLibrary.generated(4)


def _switch(a, b):
    """Robots exactly in shape a, desired shape b, slots assigned by ot.emd (squared costs)."""
    p, t = LIB[a].slots, LIB[b].slots
    perm = np.argmax(ot.emd(np.ones(4), np.ones(4), ot.dist(p, t)), axis=1)
    return p, t[perm]


def test_sideways_displacement_gives_twice_delta():
    for n, name in ((4, "triangle"), (7, "line"), (12, "k5")):
        t = FormationLibrary.generated(n)[name].slots
        for k in (0, n - 1):
            p = t.copy()
            p[k, 1] += 0.3
            assert formation_distance_error(p, t) == pytest.approx(0.6)
            assert translation_rms_error(p, t) == pytest.approx(0.3 * np.sqrt((n - 1) / n) / np.sqrt(n))


def test_calibration_table_of_the_reference():
    p, t = _switch("line", "triangle")
    assert similarity_error(p, t, "sq") == pytest.approx(0.270, abs=5e-4)
    assert similarity_error(p, t, "dist") == pytest.approx(0.101, abs=5e-4)
    assert formation_distance_error(p, t) == pytest.approx(2.75, abs=5e-3)
    p, t = _switch("triangle", "square")
    assert similarity_error(p, t, "sq") == pytest.approx(0.162, abs=5e-4)
    assert similarity_error(p, t, "dist") == pytest.approx(0.043, abs=5e-4)
    # one robot 0.2 m sideways in the line: E_dist 0.40, E_sim 0.026
    line = LIB["line"].slots
    q = line.copy()
    q[1, 1] += 0.2
    assert formation_distance_error(q, line) == pytest.approx(0.40)
    assert similarity_error(q, line) == pytest.approx(0.026, abs=5e-4)


def test_similarity_is_invariant_to_translation_rotation_and_scale():
    rng = np.random.default_rng(0)
    p, t = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    base = similarity_error(p, t)
    moved = 2.5 * rotate(p, 0.9) + np.array([3.0, -7.0])
    assert similarity_error(moved, t) == pytest.approx(base, rel=1e-9)
    assert np.allclose(np.diag(normalized_laplacian(p)), 1.0)


def test_procrustes_family():
    t = LIB["triangle"].slots
    p = 1.7 * rotate(t, 0.6) + [4.0, 1.0]
    assert procrustes_sim_error(p, t) == pytest.approx(0.0, abs=1e-9)
    assert procrustes_se2_error(rotate(t, 0.6) + [4.0, 1.0], t) == pytest.approx(0.0, abs=1e-9)
    assert procrustes_se2_error(p, t) > 0.1  # SE(2) does not forgive the scale
    assert translation_rms_error(rotate(t, 0.6), t) > 0.1  # nor does e_T forgive rotation
    noisy = p + np.random.default_rng(1).normal(0, 0.05, p.shape)
    assert 0.0 < procrustes_sim_error(noisy, t) < 0.2


def test_label_free_errors_are_zero_for_a_permuted_copy():
    t = np.random.default_rng(5).uniform(-2, 2, (5, 2))  # no symmetry
    p = t[[2, 0, 4, 1, 3]] + [1.0, 1.0]
    for err in (formation_distance_error, similarity_error, procrustes_se2_error, procrustes_sim_error):
        assert err(p, t) > 1e-3
        assert label_free(err, p, t) == pytest.approx(0.0, abs=1e-9)
    big = FormationLibrary.generated(10)["k4"].slots  # alternating steps beyond N = 5
    perm = np.random.default_rng(3).permutation(10)
    assert label_free(procrustes_se2_error, rotate(big[perm], 0.3), big) == pytest.approx(0.0, abs=1e-9)


def test_time_average_readings():
    e = np.ones(120)  # 60 s at 0.5 s
    assert time_average(e) == 1.0
    assert time_average(e, reading="per_time") == pytest.approx(2.0)
    assert time_average(e, reading="literal") < 0.04  # why the literal Eq. 10 is rejected


def test_convergence_time_needs_the_hold():
    t = np.arange(0, 20, 0.5)
    e = np.where(t < 6.0, 1.0, 0.1)
    e[(t >= 7.0) & (t < 7.5)] = 0.9  # a relapse: the hold restarts after it
    assert convergence_time(t, e, threshold=0.4, hold=2.0) == pytest.approx(7.5)
    assert convergence_time(t, np.ones_like(t), threshold=0.4) is None


def test_wilson_interval_for_19_of_20():
    lo, hi = wilson_interval(19, 20)
    assert lo == pytest.approx(0.764, abs=1e-3) and hi == pytest.approx(0.991, abs=1e-3)
    assert wilson_interval(20, 20)[1] == 1.0


def test_compiled_sample_equals_the_pure_functions():
    from deform_env.metrics import _sample_errors

    rng = np.random.default_rng(7)
    for n in (2, 4, 9):
        p, t = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
        got = _sample_errors(p, t, True)
        want = (formation_distance_error(p, t), similarity_error(p, t), translation_rms_error(p, t), procrustes_se2_error(p, t), procrustes_sim_error(p, t))
        assert np.allclose(got, want, atol=1e-6)
        assert _sample_errors(p, t, False)[1] == pytest.approx(similarity_error(p, t, "dist"))
