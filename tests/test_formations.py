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


def _textbook_add_row(cost, i, u, v, p, way):
    """e-maxx's Hungarian step as printed, in plain Python: a pass over the free columns, then
    a second pass raising the path's potentials and lowering every other column's ``minv``."""
    n = cost.shape[0]
    p[0] = i
    j0 = 0
    minv = [np.inf] * (n + 1)
    used = [False] * (n + 1)
    while True:
        used[j0] = True
        i0, delta, j1 = p[j0], np.inf, 0
        for j in range(1, n + 1):
            if not used[j]:
                cur = cost[i0 - 1, j - 1] - u[i0] - v[j]
                if cur < minv[j]:
                    minv[j], way[j] = cur, j0
                if minv[j] < delta:
                    delta, j1 = minv[j], j
        for j in range(n + 1):
            if used[j]:
                u[p[j]] += delta
                v[j] -= delta
            else:
                minv[j] -= delta
        j0 = j1
        if p[j0] == 0:
            break
    while True:
        j1 = way[j0]
        p[j0] = p[j1]
        j0 = j1
        if j0 == 0:
            break


def test_the_one_pass_hungarian_step_is_the_textbook_step_bit_for_bit():
    """``_add_row`` (one pass over the columns, the other column's ``minv`` lowered when next
    read) leaves the potentials and the assignment of the textbook step exactly, on random
    costs and on small-integer costs full of ties; and the rise it returns is the dual
    objective's, up to rounding."""
    from deform_env.label_free import _add_row

    rng = np.random.default_rng(5)
    for trial in range(300):
        n = int(rng.integers(1, 30))
        cost = rng.integers(0, 4, (n, n)).astype(float) if trial % 2 else rng.random((n, n)) * 10
        u, v, p, way = np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1, np.int64), np.zeros(n + 1, np.int64)
        ru, rv, rp, rway = [0.0] * (n + 1), [0.0] * (n + 1), [0] * (n + 1), [0] * (n + 1)
        minv, used, tree = np.empty(n + 1), np.empty(n + 1, np.bool_), np.empty(n + 1, np.int64)
        for i in range(1, n + 1):
            before = u[1:].sum() + v[1:].sum()
            rise = _add_row(cost, i, u, v, p, way, minv, used, tree)
            _textbook_add_row(cost, i, ru, rv, rp, rway)
            assert u.tolist() == ru and v.tolist() == rv and p.tolist() == rp, (trial, i)
            assert u[1:].sum() + v[1:].sum() - before == pytest.approx(rise, abs=1e-9 * (1 + abs(before)))


@pytest.mark.parametrize("n", [4, 12, 50])
def test_a_warm_solve_given_a_limit_stops_only_where_the_error_exceeds_it(n):
    """``_assignment_cost_warm(..., limit)``: inf only when the true error exceeds the limit
    (then the warm start it leaves still gives the cold total next time), the cold total bit
    for bit otherwise; a limit just under the error never stops a solve that wins."""
    from deform_env.label_free import _assignment_cost, _assignment_cost_warm

    lib = FormationLibrary.generated(n)
    rng = np.random.default_rng(300 + n)
    stopped = 0
    for trial in range(200):
        f = lib.formations[rng.integers(len(lib))]
        pos = rotate(f.slots, 0.2) + rng.normal(0, [0.05, 0.5, 2.0][trial % 3], (n, 2))
        c = ((pos[:, None] - lib.formations[rng.integers(len(lib))].slots[None]) ** 2).sum(-1)
        total = _assignment_cost(c)
        err = np.sqrt(total / n)
        duals, cols = rng.normal(0, 1, n), rng.permutation(n)
        limit = err * float(rng.choice([0.2, 0.5, 0.9, 0.999, 1.0, 1.5]))
        got = _assignment_cost_warm(c, duals, cols, limit)
        if got == np.inf:
            stopped += 1
            assert err > limit, (trial, err, limit)
            assert _assignment_cost_warm(c, duals, cols) == total  # the partial warm start it left
        else:
            assert got == total, trial
        assert _assignment_cost_warm(c, np.zeros(n), np.full(n, -1), err) == total  # its own error: never stopped
    assert stopped > 20  # the limit did stop solves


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


def test_an_assignment_called_unique_is_scipys_and_a_tie_is_not_unique():
    """``_unique_assignment``: where it says its optimum is the only one, it is SciPy's
    ``linear_sum_assignment``'s (random costs, small-integer costs full of ties, robots and slots
    lined up on a common coordinate as along a wall, warm starts good and bad); an exact tie is
    never called unique, and random costs mostly are."""
    from deform_env.label_free import _unique_assignment

    rng = np.random.default_rng(11)
    unique_random = 0
    for trial in range(4000):
        n = int(rng.integers(1, 30))
        kind = trial % 4
        if kind == 0:
            c = rng.random((n, n))
        elif kind == 1:
            c = rng.integers(0, 3, (n, n)).astype(float)
        else:
            p, t = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
            if kind == 2:
                p[: n // 2, 0], t[: n // 2, 1] = 1.0, 0.5
            else:
                p, t = np.round(p, 1), np.round(t, 1)
            c = ((p[:, None] - t[None]) ** 2).sum(-1)
        duals, cols = (np.zeros(n), np.full(n, -1, np.int64)) if trial % 2 else (rng.normal(size=n), rng.permutation(n))
        unique, got = _unique_assignment(c, duals, cols)
        if unique:
            assert np.array_equal(got, linear_sum_assignment(c)[1]), trial
            unique_random += kind == 0
        assert sorted(got) == list(range(n))
    assert unique_random > 900  # of 1000
    for n in (2, 3, 7):
        tie = np.ones((n, n))  # every assignment the same total
        assert not _unique_assignment(tie, np.zeros(n), np.full(n, -1, np.int64))[0]


def test_a_team_of_fours_enumerated_optimum_is_the_hungarian_total_where_called_unique():
    """``_assignment4``: where it calls its least total the only optimum, that total is the
    Hungarian method's bit for bit (random costs, costs of decimal fractions whose equal sums
    round differently in different orders, robots near a permutation of the slots, and a
    team's own distances, all ties); a NaN or inf cost is never called unique."""
    from deform_env.label_free import _assignment4

    rng = np.random.default_rng(44)
    unique = 0
    for trial in range(8000):
        kind = trial % 4
        if kind == 0:
            c = rng.uniform(0, 2, (4, 4))
        elif kind == 1:
            c = rng.choice([0.1, 0.2, 0.3, 0.6, 0.7, 1.1], (4, 4))
        elif kind == 2:
            a = rng.uniform(-1, 1, (4, 2))
            c = ((a[:, None] - a[rng.permutation(4)][None] - rng.normal(0, 1e-3, (4, 2))) ** 2).sum(-1)
        else:
            a = rng.uniform(-1, 1, (4, 2))
            c = ((a[:, None] - a[None]) ** 2).sum(-1)
        total, is_unique = _assignment4(c)
        if is_unique:
            unique += 1
            assert total == _assignment_cost(c), (trial, c)
        assert total <= _assignment_cost(c) * (1 + 1e-12)
    assert 4000 < unique < 8000
    for bad in (np.nan, np.inf):
        c = rng.uniform(0, 2, (4, 4))
        c[1, 2] = bad
        assert not _assignment4(c)[1]
