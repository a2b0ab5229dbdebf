"""The compiled arithmetic of the label-free formation error: robots matched to slots by an
optimal assignment, on arrays only.

:func:`deform_env.formations.label_free_error` (the RMS slot error of a team against a
formation turned to the team's heading and centred on its centroid, whichever robot holds which
slot) solves :func:`_assignment_cost`, a Hungarian method on the squared distances.
:func:`deform_env.formations.closest_label_free` runs :func:`_closest_label_free`: the library
shape of least error without solving the assignments that cannot win (the marginal and the
dual lower bounds, then solves warm-started from each shape's last one,
:func:`_assignment_cost_warm`).  The env's compiled step (:mod:`deform_env.kernels`) calls
the same functions.  The shapes and the functions taking them live in
:mod:`deform_env.formations`.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["mean_heading", "sorted_centred", "warm_start"]


@nb.njit(cache=True, inline="always")
def _add_row(cost, i, u, v, p, way, minv, used, tree):  # pragma: no cover - compiled
    """Add row ``i`` (from 1) to the assignment ``p`` (``p[j]``: the row in column j, 0 for
    none; both from 1) by a shortest augmenting path in the reduced costs
    ``cost[r - 1, j - 1] - u[r] - v[j]``, updating the potentials ``u``, ``v``; ``way``,
    ``minv``, ``used`` and ``tree`` are ``(n + 1,)`` work arrays.

    The textbook step (e-maxx's Hungarian method) ends each pass over the columns with a
    second pass, the potentials of the path's columns and rows raised by the step ``delta``
    and every other column's ``minv`` lowered by it.  Here the columns on the path are kept in
    ``tree``, so that second pass visits those only, and each other column's ``minv`` is
    lowered at the start of the next pass, just before it is read (by zero in the first):
    every value read is the one the textbook step reads, so the same potentials and assignment
    bit for bit, in one pass over the columns instead of two."""
    n = cost.shape[0]
    p[0] = i
    j0 = 0
    minv[:] = np.inf
    used[:] = False
    k = 0  # columns on the path so far, in tree[:k]
    delta = 0.0
    rise = 0.0
    while True:
        used[j0] = True
        tree[k] = j0
        k += 1
        i0 = p[j0]
        ui = u[i0]
        row = cost[i0 - 1]
        last = delta  # the previous pass's step, still to be taken off each free column's minv
        delta = np.inf
        j1 = 0
        for j in range(1, n + 1):
            if not used[j]:
                m = minv[j] - last
                cur = row[j - 1] - ui - v[j]
                if cur < m:
                    m = cur
                    way[j] = j0
                minv[j] = m
                if m < delta:
                    delta = m
                    j1 = j
        for t in range(k):
            jj = tree[t]
            u[p[jj]] += delta
            v[jj] -= delta
        rise += delta
        j0 = j1
        if p[j0] == 0:
            break
    while True:
        j1 = way[j0]
        p[j0] = p[j1]
        j0 = j1
        if j0 == 0:
            break
    return rise


@nb.njit(cache=True)
def _assignment_cost(cost):  # pragma: no cover - compiled
    """Minimum total of a square cost matrix over permutations (Hungarian, O(n^3))."""
    n = cost.shape[0]
    return _assignment_cost_in(cost, np.empty(n + 1), np.empty(n + 1), np.empty(n + 1, np.int64), np.empty(n + 1, np.int64), np.empty(n + 1),
                               np.empty(n + 1, np.bool_))


@nb.njit(cache=True)
def _assignment_cost_in(cost, u, v, p, way, minv, used):  # pragma: no cover - compiled
    """:func:`_assignment_cost` in the given ``(n + 1,)`` work arrays (their contents do not
    matter), so that a loop over many matrices allocates them once."""
    return _assignment_cost_tree(cost, u, v, p, way, minv, used, np.empty(cost.shape[0] + 1, np.int64))


@nb.njit(cache=True, _nrt=False)
def _assignment_cost_tree(cost, u, v, p, way, minv, used, tree):  # pragma: no cover - compiled
    """:func:`_assignment_cost_in` with its ``tree`` work array ``(n + 1,)`` int too."""
    n = cost.shape[0]
    u[:] = 0.0
    v[:] = 0.0
    p[:] = 0
    way[:] = 0
    for i in range(1, n + 1):
        _add_row(cost, i, u, v, p, way, minv, used, tree)
    total = 0.0
    for j in range(1, n + 1):
        total += cost[p[j] - 1, j - 1]
    return total


_EPS = float(np.finfo(np.float64).eps)


@nb.njit(cache=True)
def _dual_bound(cost, v, off):  # pragma: no cover - compiled
    """A lower bound (m^2) of every assignment's total of ``cost (n, n)``, less a bound of its
    own rounding: the column potentials ``v[off:off + n]``, each row's ``u_i`` the least
    ``c_ij - v_j`` (so every reduced cost is >= 0), and ``sum u + sum v`` (weak duality).  Each
    difference and each partial sum rounds by a few ulps of the magnitudes summed, so the bound
    is lowered by ``8 n eps`` times their sum, and bounds the total as the solvers sum it."""
    n = cost.shape[0]
    v_max = 0.0
    for jj in range(n):
        v_max = max(v_max, abs(v[off + jj]))
    lb, scale = 0.0, 0.0
    for i in range(n):
        m = np.inf
        for jj in range(n):
            m = min(m, cost[i, jj] - v[off + jj])
        lb += m + v[off + i]
        scale += abs(m) + abs(v[off + i]) + 2.0 * v_max
    return lb - 8.0 * n * _EPS * scale


@nb.njit(cache=True)
def _assignment_cost_warm(cost, duals, cols, limit=np.inf):  # pragma: no cover - compiled
    """:func:`_assignment_cost` started from a previous solution: the column potentials
    ``duals (n,)`` and each row's column ``cols (n,)`` (-1: none) of an earlier, similar cost
    matrix, both updated in place to this one's.

    The rows take the potentials ``u_i = min_j (c_ij - v_j)`` (so every reduced cost is >= 0)
    and keep their previous column where it is still the least, once per column; then each
    other row takes its least column where that is still free (an edge of zero reduced cost,
    as the matching needs); only the rows left are added by shortest augmenting paths, as in
    :func:`_assignment_cost`.  The
    result is an optimal assignment, the one :func:`_assignment_cost` finds wherever the
    optimum wins by more than rounding, and its total is summed in the same order (column by
    column), so the same float.  Where two assignments' totals differ only in the last bits
    (a near-tie; both solvers are exact only up to rounding) either one may be returned, whose
    totals differ in the last bits.  Between control periods few rows change column: a 50 x 50
    problem costs a fraction of a cold solve.  The potentials are stored shifted to mean zero
    (a common shift keeps them optimal; the solver only lowers them).

    ``limit`` (m): give up, returning inf and leaving ``duals`` and ``cols`` as they were, once
    the error ``sqrt(total / n)`` is sure to exceed ``limit (1 + 1e-9)``: after a row is added,
    when the dual objective (which each step raises, see :func:`_add_row`) passes it, and
    :func:`_dual_bound` of the potentials then confirms it.  A search for the least error
    passes the best error found so far: a shape that cannot win stops early.
    """
    n = cost.shape[0]
    u = np.zeros(n + 1)
    v = np.zeros(n + 1)
    p = np.zeros(n + 1, np.int64)  # p[j]: the row (from 1) in column j (from 1), 0 for none
    way = np.zeros(n + 1, np.int64)
    matched = np.zeros(n + 1, np.bool_)
    least = np.empty(n, np.int64)  # each row's first column of least reduced cost
    for j in range(n):
        v[j + 1] = duals[j]
    for i in range(n):
        best, bj = np.inf, 0
        for j in range(n):
            r = cost[i, j] - v[j + 1]
            if r < best:
                best, bj = r, j
        u[i + 1] = best
        least[i] = bj
        c = cols[i]
        if c >= 0 and p[c + 1] == 0 and cost[i, c] - v[c + 1] == best:
            p[c + 1] = i + 1
            matched[i + 1] = True
    for i in range(n):  # then a row whose column changed takes its least column, if still free
        if not matched[i + 1] and p[least[i] + 1] == 0:
            p[least[i] + 1] = i + 1
            matched[i + 1] = True
    minv = np.empty(n + 1)
    used = np.empty(n + 1, np.bool_)
    tree = np.empty(n + 1, np.int64)
    cut = limit < np.inf
    objective = 0.0  # sum u + sum v, kept as the steps raise it (a cheap signal: rounding aside)
    if cut:
        for i in range(1, n + 1):
            objective += u[i] + v[i]
    for i in range(1, n + 1):
        if matched[i]:
            continue
        rise = _add_row(cost, i, u, v, p, way, minv, used, tree)
        if cut:
            objective += rise
            if objective > 0.0 and np.sqrt(objective / n) > limit * (1.0 + 1e-9):
                cut = False  # one confirmation at most: the rigorous bound, O(n^2)
                lb = _dual_bound(cost, v, 1)
                if lb > 0.0 and np.sqrt(lb / n) > limit * (1.0 + 1e-9):
                    break
    complete = True
    for j in range(1, n + 1):
        if p[j] == 0:
            complete = False
    shift = v[1:].mean()  # potentials only fall; a common shift keeps them near zero (and optimal)
    if not complete:  # given up: the potentials so far and the rows matched so far, for the next start
        cols[:] = -1
        for j in range(1, n + 1):
            duals[j - 1] = v[j] - shift
            if p[j] > 0:
                cols[p[j] - 1] = j - 1
        return np.inf
    total = 0.0
    for j in range(1, n + 1):
        total += cost[p[j] - 1, j - 1]
        duals[j - 1] = v[j] - shift
        cols[p[j] - 1] = j - 1
    return total


@nb.njit(cache=True)
def _unique_assignment(cost, duals, cols):  # pragma: no cover - compiled
    """``(unique, cols)``: the optimal assignment of ``cost (n, n)`` (``cols[i]``, row i's
    column), warm-started from ``duals``, ``cols`` (:func:`_assignment_cost_warm`, updated in
    place; the result is a copy), and whether it is the only optimum by a margin.

    With the row potentials ``u_i`` that make each row's own edge tight, any other assignment
    totals this one's plus the reduced costs ``c_ij - u_i - v_j`` of its edges off this one,
    and those edges form cycles of "row i takes the column of row k" steps.  So where no such
    cycle runs through near-tight edges only (reduced cost at most ``1e-9`` of the magnitudes;
    a depth-first search of that graph), every other assignment totals at least that margin
    more, far beyond the rounding of a floating-point solver, and every exact solver returns
    this one (SciPy's ``linear_sum_assignment`` included).  Not unique: a tie or a near-tie,
    which solvers may break differently; the caller asks its reference solver then."""
    _assignment_cost_warm(cost, duals, cols)
    n = cost.shape[0]
    scale = 0.0
    for i in range(n):
        scale = max(scale, abs(duals[i]))
        for j in range(n):
            scale = max(scale, abs(cost[i, j]))
    tol = 1e-9 * scale
    row_of = np.empty(n, np.int64)
    for i in range(n):
        row_of[cols[i]] = i
    # step[i, k]: row i may take row k's column at a near-zero reduced cost
    step = np.zeros((n, n), np.bool_)
    for i in range(n):
        ci = cols[i]
        ui = cost[i, ci] - duals[ci]
        for j in range(n):
            if j != ci and cost[i, j] - ui - duals[j] <= tol:
                step[i, row_of[j]] = True
    # a cycle in that graph: iterative depth-first search (0 new, 1 on the path, 2 done)
    state = np.zeros(n, np.int64)
    stack = np.empty(n, np.int64)
    nxt = np.zeros(n, np.int64)  # each node's next neighbour to try
    for root in range(n):
        if state[root] != 0:
            continue
        depth = 0
        stack[0] = root
        state[root] = 1
        nxt[root] = 0
        while depth >= 0:
            a = stack[depth]
            k = nxt[a]
            while k < n and not step[a, k]:
                k += 1
            if k == n:
                state[a] = 2
                depth -= 1
                continue
            nxt[a] = k + 1
            if state[k] == 1:
                return False, cols.copy()
            if state[k] == 0:
                state[k] = 1
                nxt[k] = 0
                depth += 1
                stack[depth] = k
    return True, cols.copy()


@nb.njit(cache=True, inline="always")
def _centred_cost(px, py, slots, c, s, cost, tx, ty):  # pragma: no cover - compiled
    """``cost[i, j]``: squared distance from centred robot i (``px``, ``py``) to slot j of
    ``slots (N, 2)``, centred and turned by the heading whose cosine and sine are ``c``, ``s``;
    ``tx``, ``ty`` ``(N,)`` work arrays (the turned slots, m)."""
    n = px.shape[0]
    mx = slots[:, 0].mean()
    my = slots[:, 1].mean()
    for j in range(n):
        sx, sy = slots[j, 0] - mx, slots[j, 1] - my
        tx[j], ty[j] = c * sx - s * sy, s * sx + c * sy
    for i in range(n):  # row by row: each row's entries side by side in memory
        for j in range(n):
            cost[i, j] = (px[i] - tx[j]) ** 2 + (py[i] - ty[j]) ** 2


#: the margin (relative to the totals' scale) by which the least total must beat every other
#: order's for :func:`_assignment4`'s to be taken as the Hungarian method's
_UNIQUE_MARGIN = 1e-9


@nb.njit(cache=True, _nrt=False)
def _assignment4(cost):  # pragma: no cover - compiled
    """The least total of a ``(4, 4)`` cost matrix over its 24 permutations, each summed as
    :func:`_assignment_cost_in` sums its optimum (column by column from 0.0, the row of column
    j added j-th), and whether it is the only optimum by far more than rounding.

    Where it is (the second least total exceeds it by ``_UNIQUE_MARGIN`` of the totals'
    scale), the Hungarian method finds the same order and sums the same terms in the same
    order: the same total, bit for bit.  Otherwise (a tie, a near tie, a NaN or inf cost) the
    caller solves the assignment.

    Returns:
        ``(least (m^2), unique)``.
    """
    big = 0.0
    for i in range(4):
        for j in range(4):
            c = cost[i, j]
            if not (c >= 0.0 and c < np.inf):
                return np.inf, False
            big = max(big, c)
    best, second = np.inf, np.inf
    for a in range(4):
        s0 = 0.0 + cost[a, 0]
        for b in range(4):
            if b == a:
                continue
            s1 = s0 + cost[b, 1]
            for c in range(4):
                if c == a or c == b:
                    continue
                t = (s1 + cost[c, 2]) + cost[6 - a - b - c, 3]
                if t < best:
                    best, second = t, best
                elif t < second:
                    second = t
    return best, second - best > _UNIQUE_MARGIN * (best + 4.0 * big)


@nb.njit(cache=True)
def _label_free_errors(positions, slots, heading):  # pragma: no cover - compiled
    """The label-free error (m) of every formation of ``slots (F, N, 2)`` at ``heading`` (rad)."""
    return _label_free_errors_of(positions, slots, np.arange(slots.shape[0]), heading)


@nb.njit(cache=True)
def _label_free_errors_of(positions, slots, cand, heading):  # pragma: no cover - compiled
    """:func:`_label_free_errors` of the formations ``slots[cand]`` (``cand``: indices), the
    assignment's work arrays allocated once for all of them."""
    n = positions.shape[0]
    out = np.empty(cand.shape[0])
    wf, wi, used = errors_work(n)
    _label_free_errors_into(positions, slots, cand, heading, out, wf, wi, used)
    return out


@nb.njit(cache=True)
def errors_work(n):  # pragma: no cover - compiled
    """The work arrays of :func:`_label_free_errors_into` for a team of ``n``: float, int, bool."""
    return np.empty(n * n + 7 * n + 3), np.empty(3 * (n + 1), np.int64), np.empty(n + 1, np.bool_)


@nb.njit(cache=True, _nrt=False)
def _label_free_errors_into(positions, slots, cand, heading, out, wf, wi, used):  # pragma: no cover - compiled
    """:func:`_label_free_errors_of` into ``out (len(cand),)``, in the work arrays of
    :func:`errors_work`."""
    n = positions.shape[0]
    c, s = np.cos(heading), np.sin(heading)
    px, py = wf[:n], wf[n : 2 * n]
    mx, my = positions[:, 0].mean(), positions[:, 1].mean()
    for i in range(n):
        px[i] = positions[i, 0] - mx
        py[i] = positions[i, 1] - my
    tx, ty = wf[2 * n : 3 * n], wf[3 * n : 4 * n]
    o = 4 * n
    u, v, minv = wf[o : o + n + 1], wf[o + n + 1 : o + 2 * n + 2], wf[o + 2 * n + 2 : o + 3 * n + 3]
    cost = wf[o + 3 * n + 3 : o + 3 * n + 3 + n * n].reshape(n, n)
    p, way, tree = wi[: n + 1], wi[n + 1 : 2 * n + 2], wi[2 * n + 2 : 3 * n + 3]
    for f in range(cand.shape[0]):
        _centred_cost(px, py, slots[cand[f]], c, s, cost, tx, ty)
        if n == 4:  # a team of four by enumeration, where its optimum is the only one
            total, unique = _assignment4(cost)
            if unique:
                out[f] = np.sqrt(total / n)
                continue
        out[f] = np.sqrt(_assignment_cost_tree(cost, u, v, p, way, minv, used, tree) / n)


def sorted_centred(slots: np.ndarray) -> np.ndarray:
    """``(F, 2, N)``: each formation's slots ``(F, N, 2)`` centred, their x and their y
    coordinates each sorted (the marginal bound of :func:`deform_env.formations.closest_label_free`)."""
    c = slots - slots.mean(axis=1, keepdims=True)
    return np.ascontiguousarray(np.sort(c.transpose(0, 2, 1), axis=2))


@nb.njit(cache=True)
def _marginal_bounds(px, py, sorted_slots, cand, c, s):  # pragma: no cover - compiled
    """``(len(cand),)`` a lower bound of each candidate's assignment total (m^2), less a bound
    of its rounding: the centred team ``px``, ``py`` turned into the formation frame (by minus
    the heading, cosine ``c``, sine ``s``), matched coordinate by coordinate.

    For every assignment, sum |a_i - t_j|^2 is the sum of its x parts and of its y parts, and
    each part is at least the least 1-D matching of those coordinates, which pairs them in
    sorted order (the rearrangement inequality).  A rotation keeps every distance, so the
    bound holds for the turned slots the solver uses.  It is never below the norm bound
    (| |P| - |T| |)^2 (Cauchy-Schwarz), and costs O(N) per formation.
    """
    n = px.shape[0]
    ax = np.sort(c * px + s * py)
    ay = np.sort(c * py - s * px)
    norm_p = 0.0
    for i in range(n):
        norm_p += px[i] * px[i] + py[i] * py[i]
    out = np.empty(cand.shape[0])
    for j in range(cand.shape[0]):
        ss = sorted_slots[cand[j]]
        lb, norm_t = 0.0, 0.0
        for i in range(n):
            lb += (ax[i] - ss[0, i]) ** 2 + (ay[i] - ss[1, i]) ** 2
            norm_t += ss[0, i] * ss[0, i] + ss[1, i] * ss[1, i]
        # the rounding of the turn, the centring and the sums here and in the solver's total:
        # a few ulps of the magnitudes summed per term, generously
        out[j] = lb - 32.0 * n * _EPS * (norm_p + norm_t)
    return out


@nb.njit(cache=True)
def _closest_label_free(positions, slots, sorted_slots, cand, heading, first, duals, cols):  # pragma: no cover - compiled
    n = positions.shape[0]
    c, s = np.cos(heading), np.sin(heading)
    px = positions[:, 0] - positions[:, 0].mean()
    py = positions[:, 1] - positions[:, 1].mean()
    cost = np.empty((n, n))
    tx, ty = np.empty(n), np.empty(n)
    best_err, best_j = np.inf, -1
    first_j = -1
    for j in range(cand.shape[0]):
        if cand[j] == first:
            first_j = j
    bound = _marginal_bounds(px, py, sorted_slots, cand, c, s)
    order = np.argsort(bound, kind="mergesort")  # the least bound first: the likeliest winners
    for t in range(cand.shape[0] + 1):
        if t == 0:
            j = first_j  # the last closest shape first: the likeliest to set a tight bound
            if j < 0:
                continue
        else:
            j = order[t - 1]
            if j == first_j:
                continue
        if best_j >= 0:
            # the cheapest bound first; the others come in increasing bound, so none of them can win
            if bound[j] > 0.0 and np.sqrt(bound[j] / n) > best_err * (1.0 + 1e-9):
                if t > 0:
                    break
                continue
        _centred_cost(px, py, slots[cand[j]], c, s, cost, tx, ty)
        if best_j >= 0:
            # a lower bound of the assignment's total, the dual one of the shape's last
            # potentials (zero at first)
            lb = _dual_bound(cost, duals[cand[j]], 0)
            if lb > 0.0 and np.sqrt(lb / n) > best_err * (1.0 + 1e-9):
                continue
        # the solve stops once the shape cannot beat the best one (its error inf then)
        err = np.sqrt(_assignment_cost_warm(cost, duals[cand[j]], cols[cand[j]], best_err) / n)
        if err < best_err or (err == best_err and j < best_j):
            best_err, best_j = err, j
    return best_j, best_err


def warm_start(formations: int, robots: int) -> tuple[np.ndarray, np.ndarray]:
    """The empty warm start of :func:`deform_env.formations.closest_label_free`: zero potentials, no columns,
    ``(formations, robots)`` each."""
    return np.zeros((formations, robots)), np.full((formations, robots), -1, np.int64)


@nb.njit(cache=True, _nrt=False)
def mean_heading(headings):  # pragma: no cover - compiled
    """Circular mean of headings ``(N,)``, rad."""
    sx, sy = 0.0, 0.0
    for t in headings:
        sx += np.cos(t)
        sy += np.sin(t)
    return np.arctan2(sy, sx)
