"""The formation library (the authors' generator) and the label-free shape error."""

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from deform_env.formations import FormationLibrary, label_free_error, rotate
from deform_env.label_free import _assignment_cost


def test_n4_library_is_the_papers_fig5():
    lib = FormationLibrary.generated(4)
    assert lib.names == ["line", "triangle", "square", "column"]
    assert [f.width for f in lib] == [2.4, 1.6, 0.8, 0.3]
    assert np.allclose(lib["line"].slots, [(0, 0), (0, -0.8), (0, -1.6), (0, 0.8)])
    assert np.allclose(lib["triangle"].slots, [(0, 0), (-0.8, 0), (-0.8, 0.8), (-0.8, -0.8)])
    assert np.allclose(lib["square"].slots, [(0, 0), (-0.8, 0), (0, -0.8), (-0.8, -0.8)])
    assert np.allclose(lib["column"].slots, [(0, 0), (-1.6, 0), (-0.8, 0), (-2.4, 0)])
    assert lib[3] is lib["triangle"]


def test_n12_matches_the_released_code():
    lib = FormationLibrary.generated(12)
    assert np.allclose(lib[6].slots[:4], [(0, 0), (-0.8, -1.6), (-0.8, -0.8), (-0.8, 0)])
    assert np.allclose(lib[5].slots[:3], [(0, 0), (-1.6, -1.2), (-1.6, -0.4)])
    assert lib[12].width == pytest.approx(8.8) and lib[1].width == 0.3


def test_explicit_library_and_errors():
    lib = FormationLibrary.from_slots({"v": [(0, 0), (-1, 1), (-1, -1)], "i": [(0, 0), (-1, 0), (-2, 0)]})
    assert lib.names == ["v", "i"] and lib.widest_fitting(1.0).name == "i"
    with pytest.raises(KeyError, match="no formation"):
        lib["hexagon"]
    with pytest.raises(ValueError, match="same number"):
        FormationLibrary.from_slots({"a": [(0, 0)], "b": [(0, 0), (1, 0)]})


def test_label_free_error_ignores_labels_position_and_is_zero_on_the_shape():
    lib = FormationLibrary.generated(4)
    f = lib["triangle"]
    pts = f.placed(np.array([3.0, -2.0]), 0.7)
    perm = pts[[2, 0, 3, 1]]
    assert label_free_error(perm, f, 0.7) < 1e-12
    assert label_free_error(perm, lib["line"], 0.7) > 0.3
    # one robot displaced by d: after re-centring the RMS error is d * sqrt((N - 1) / N) / sqrt(N)
    d = 0.2
    moved = pts.copy()
    moved[0] += rotate(np.array([d, 0.0]), 0.7)
    assert label_free_error(moved, f, 0.7) == pytest.approx(d * np.sqrt(3 / 4) / 2, rel=1e-9)


def test_hungarian_agrees_with_scipy():
    rng = np.random.default_rng(0)
    for n in (1, 2, 4, 9, 15):
        for _ in range(20):
            c = rng.random((n, n))
            r, k = linear_sum_assignment(c)
            assert _assignment_cost(c) == pytest.approx(c[r, k].sum(), abs=1e-12)


@pytest.mark.parametrize("n", [4, 12, 50])
def test_the_pruned_closest_shape_is_the_argmin_of_every_error_bit_for_bit(n):
    """``closest_label_free`` skips the assignments a lower bound rules out; its choice and its
    error must be exactly ``np.argmin`` over :func:`label_free_errors` (the first of equal
    errors), for every subset of candidates and every first guess."""
    from deform_env.formations import closest_label_free, label_free_errors

    lib = FormationLibrary.generated(n)
    rng = np.random.default_rng(n)
    for trial in range(40):
        f = lib.formations[rng.integers(len(lib))]
        heading = float(rng.uniform(-np.pi, np.pi))
        pos = rotate(f.slots, heading) + rng.normal(0.0, [0.02, 0.2, 1.0][trial % 3], (n, 2)) + rng.normal(0, 5, 2)
        errors = label_free_errors(pos, lib, heading)
        for cand in (np.arange(len(lib)), np.sort(rng.choice(len(lib), size=min(3, len(lib)), replace=False))):
            for first in (-1, int(cand[0]), int(cand[-1])):
                j, err = closest_label_free(pos, lib, cand, heading, first)
                k = int(np.argmin(errors[cand]))
                assert (j, err) == (k, float(errors[cand][k])), (n, trial, cand, first)
    # a tie picks the lower index, as argmin does
    same = FormationLibrary.generated(4)
    pos = rotate(same.formations[0].slots, 0.0)
    cand = np.array([0, 0, 1])
    assert closest_label_free(pos, same, cand, 0.0, 0)[0] == 0


@pytest.mark.parametrize("n", [4, 12, 50])
def test_the_warm_started_assignments_give_the_cold_errors_bit_for_bit(n):
    """A team that drifts step by step, the warm start kept between the calls as the
    episode's shape observer keeps it: every step the choice and the error are exactly those
    of the cold solves (``label_free_errors``), and so is each warm assignment's total."""
    from deform_env.formations import closest_label_free, label_free_errors, warm_start
    from deform_env.label_free import _assignment_cost, _assignment_cost_warm

    lib = FormationLibrary.generated(n)
    rng = np.random.default_rng(100 + n)
    warm = warm_start(len(lib), n)
    pos = rotate(lib.formations[0].slots, 0.3) + rng.normal(0, 0.05, (n, 2))
    heading = 0.3
    for step in range(150):
        pos = pos + rng.normal(0, 0.04, (n, 2))  # a few cm per step, as robots move in 0.1 s
        heading += float(rng.normal(0, 0.02))
        cand = np.arange(len(lib)) if step % 10 == 0 else np.sort(rng.choice(len(lib), size=min(3, len(lib)), replace=False))
        errors = label_free_errors(pos, lib, heading)
        j, err = closest_label_free(pos, lib, cand, heading, int(cand[0]), warm)
        k = int(np.argmin(errors[cand]))
        assert (j, err) == (k, float(errors[cand][k])), (n, step)
    duals, cols = np.zeros(n), np.full(n, -1, np.int64)
    for _ in range(100):
        c = ((pos[:, None] - lib.formations[-1].slots[None]) ** 2).sum(-1)
        assert _assignment_cost_warm(c, duals, cols) == _assignment_cost(c)
        assert sorted(cols) == list(range(n))  # a permutation
        pos = pos + rng.normal(0, 0.04, (n, 2))


def test_a_tie_between_equal_shapes_survives_the_bounds_rounding():
    """Two equal shapes, the team in formation to 1e-7 m, the higher index evaluated first and
    the warm potentials left by another step: the lower index must still win the tie, so the
    dual bound's rounding must not skip it (a case found in review: 141 of 500 before)."""
    from deform_env.formations import closest_label_free, label_free_errors, warm_start

    rng = np.random.default_rng(7)
    base = FormationLibrary.generated(4)
    for trial in range(200):
        a = base.formations[trial % 4].slots
        lib = FormationLibrary.from_slots({"a": a, "b": a.copy()})
        warm = warm_start(2, 4)
        h = rng.uniform(-3, 3)
        pos = rotate(a, h) + rng.normal(0, 1, 2) + rng.normal(0, 1e-7, (4, 2))
        closest_label_free(rng.normal(0, 3, (4, 2)), lib, np.array([0, 1]), h, -1, warm)
        for first in (-1, 1):
            got = closest_label_free(pos, lib, np.array([0, 1]), h, first, warm)
        errs = label_free_errors(pos, lib, h)
        assert got == (int(np.argmin(errs)), float(errs.min())), trial



@pytest.mark.parametrize("n", [4, 12, 50])
def test_the_marginal_bound_never_exceeds_the_assignment_total(n):
    """``_marginal_bounds`` (the coordinates matched axis by axis in the formation frame) is a
    lower bound of every formation's optimal assignment total, teams in formation to 1e-9 m
    included, and at least the norm bound (| |P| - |T| |)^2 less its rounding margin."""
    from deform_env.label_free import _assignment_cost, _centred_cost, _marginal_bounds

    lib = FormationLibrary.generated(n)
    rng = np.random.default_rng(200 + n)
    cand = np.arange(len(lib))
    cost = np.empty((n, n))
    for trial in range(30):
        h = float(rng.uniform(-np.pi, np.pi))
        f = lib.formations[rng.integers(len(lib))]
        pos = rotate(f.slots, h) + rng.normal(0.0, [1e-9, 0.05, 1.0][trial % 3], (n, 2)) + rng.normal(0, 5, 2)
        px, py = pos[:, 0] - pos[:, 0].mean(), pos[:, 1] - pos[:, 1].mean()
        c, s = np.cos(h), np.sin(h)
        bounds = _marginal_bounds(px, py, lib.sorted_slots, cand, c, s)
        norm_p = np.sqrt((px ** 2).sum() + (py ** 2).sum())
        for j in cand:
            _centred_cost(px, py, lib.slot_array[j], c, s, cost, np.empty(n), np.empty(n))
            total = _assignment_cost(cost)
            assert bounds[j] <= total, (n, trial, j, bounds[j], total)
            t = lib.slot_array[j] - lib.slot_array[j].mean(0)
            norm_t = np.sqrt((t ** 2).sum())
            margin = 64.0 * n * np.finfo(float).eps * (norm_p ** 2 + norm_t ** 2)  # the bound's own, and some
            assert bounds[j] >= (norm_p - norm_t) ** 2 - margin, (n, trial, j)
