"""Formation shapes and the formation library (the DEFORM authors' generator).

A formation is a set of N slot positions in the *formation frame* (x forward — the direction of
motion once rotated — and y to the left), slot 0 being the leader at the origin.

The library is the one the released DEFORM code generates (``docs/released_code.md``): type ``k`` puts
``k`` robots per row with a gap of 0.8 m; full rows grow forward, a partial front row is
centred; the leader is the front-row centre robot (or the one just left of centre for an even
row) and becomes slot 0.  The nominal width is ``(k - 1) * gap`` except ``k = 1`` (0.3 m,
hard-coded by the authors).  For N = 4 this is the paper's Fig. 5: line-abreast (2.4 m),
triangle (1.6 m), square (0.8 m), column (0.3 m).

Libraries given as explicit slot lists work too (:meth:`FormationLibrary.from_slots`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba as nb
import numpy as np

from .geometry import rotate

__all__ = [
    "DEFAULT_GAP",
    "Formation",
    "FormationLibrary",
    "generate_formation",
    "rotate",
    "label_free_error",
    "label_free_errors",
    "closest_label_free",
    "warm_start",
    "mean_heading",
]

#: Distance between neighbouring slots (``plan_manager/formation_interval``), metres.
DEFAULT_GAP = 0.8
#: Width the authors assign to the single-file column (k = 1), metres.
COLUMN_WIDTH = 0.3

_N4_NAMES = {4: "line", 3: "triangle", 2: "square", 1: "column"}


@dataclass(frozen=True)
class Formation:
    """One formation pattern.

    Attributes:
        name: library key (``"line"``, ``"triangle"``, ``"square"``, ``"column"``, ``"k3"``...).
        slots: ``(N, 2)`` slot offsets in the formation frame, metres; slot 0 is the leader.
        width: nominal lateral width used by the width check, metres.
        k: robots per row for generated shapes (0 for user-given shapes).
    """

    name: str
    slots: np.ndarray
    width: float
    k: int = 0

    @property
    def num_robots(self) -> int:
        return int(self.slots.shape[0])

    def circumradius(self) -> float:
        """Largest slot distance from the slot centroid, metres."""
        c = self.slots.mean(axis=0)
        return float(np.max(np.linalg.norm(self.slots - c, axis=1)))

    def placed(self, center: np.ndarray, heading: float, about: str = "centroid") -> np.ndarray:
        """World positions ``(N, 2)`` of the slots, rotated by ``heading`` (rad).

        ``about="centroid"`` puts the slot centroid at ``center``; ``"leader"`` puts slot 0 there.
        """
        ref = self.slots.mean(axis=0) if about == "centroid" else self.slots[0]
        return np.asarray(center, float) + rotate(self.slots - ref, heading)


def generate_formation(num_robots: int, k: int, gap: float = DEFAULT_GAP) -> Formation:
    """The authors' procedural shape: ``k`` robots per row, leader front-centre in slot 0.

    Args:
        num_robots: team size N >= 1.
        k: robots per row, 1 <= k <= N.
        gap: slot spacing, metres.
    """
    if not 1 <= k <= num_robots:
        raise ValueError(f"formation type k={k} must be between 1 and num_robots={num_robots}")
    rows, rem = divmod(num_robots, k)
    pts: list[tuple[float, float]] = []
    for i in range(rows):
        for j in range(k):
            pts.append((i * gap, j * gap))
    yc = (k - 1) * gap / 2.0
    if rem > 0:
        x = rows * gap
        front: list[float] = []
        if rem % 2 == 1:
            front.append(yc)
            i = 1
            while len(front) < rem:
                front.extend([yc + i * gap, yc - i * gap])
                i += 1
        else:
            front.extend([yc + gap / 2, yc - gap / 2])
            i = 1
            while len(front) < rem:
                front.extend([yc + gap / 2 + i * gap, yc - gap / 2 - i * gap])
                i += 1
        front = front[:rem]
        leader_idx = len(pts)
        pts.extend((x, y) for y in front)
    else:
        leader_idx = (rows - 1) * k + k // 2
    arr = np.asarray(pts, float)
    arr = arr - arr[leader_idx]
    arr[[0, leader_idx]] = arr[[leader_idx, 0]]  # the authors swap the leader into slot 0
    arr = np.round(arr, 12) + 0.0
    width = COLUMN_WIDTH if k == 1 else round((k - 1) * gap, 12)
    if num_robots == 4:
        name = _N4_NAMES[k]
    else:
        name = "line" if k == num_robots else "column" if k == 1 else f"k{k}"
    # the row axis of the generator is y; the formation frame has y to the left, as generated
    return Formation(name=name, slots=arr, width=float(width), k=k)


@dataclass(frozen=True)
class FormationLibrary:
    """An ordered set of formations, widest first.

    Attributes:
        formations: the shapes, sorted by decreasing ``width``.
    """

    formations: tuple[Formation, ...]
    gap: float = DEFAULT_GAP
    _by_name: dict = field(default_factory=dict, repr=False, compare=False)
    _stacked: np.ndarray = field(default=None, init=False, repr=False, compare=False)
    _sorted: np.ndarray = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        ordered = tuple(sorted(self.formations, key=lambda f: -f.width))
        object.__setattr__(self, "formations", ordered)
        sizes = {f.num_robots for f in ordered}
        if len(sizes) != 1:
            raise ValueError(f"all formations of a library need the same number of slots, got {sizes}")
        object.__setattr__(self, "_stacked", np.stack([f.slots for f in ordered]).astype(np.float64))
        object.__setattr__(self, "_sorted", sorted_centred(self._stacked))
        self._by_name.update({f.name: f for f in ordered})
        for f in ordered:
            if f.k:
                self._by_name.setdefault(f"k{f.k}", f)

    @staticmethod
    def generated(num_robots: int, gap: float = DEFAULT_GAP) -> FormationLibrary:
        """The authors' library: types k = N, N-1, ..., 1.

        For every N the names ``line`` (k = N) and ``column`` (k = 1) exist, and so do the N = 4
        names as aliases: ``triangle`` = k = N - 1 (leader in front of one row) and ``square`` =
        k = round(sqrt(N)) (a compact block), so a scenario written for 4 robots works for any N.
        """
        if num_robots < 1:
            raise ValueError(f"num_robots must be >= 1, got {num_robots}")
        lib = FormationLibrary(tuple(generate_formation(num_robots, k, gap) for k in range(num_robots, 0, -1)), gap)
        lib._by_name.setdefault("triangle", lib[max(1, num_robots - 1)])
        lib._by_name.setdefault("square", lib[max(1, int(round(np.sqrt(num_robots))))])
        return lib

    @staticmethod
    def from_slots(shapes: dict[str, np.ndarray | list], widths: dict[str, float] | None = None) -> FormationLibrary:
        """A library from explicit slot lists ``{name: [(x, y), ...]}`` (slot 0 = leader).

        The width of a shape defaults to its lateral (y) extent.
        """
        forms = []
        for name, slots in shapes.items():
            arr = np.asarray(slots, float).reshape(-1, 2)
            w = (widths or {}).get(name, float(np.ptp(arr[:, 1])))
            forms.append(Formation(name=name, slots=arr, width=float(w)))
        return FormationLibrary(tuple(forms))

    @property
    def num_robots(self) -> int:
        return self.formations[0].num_robots

    @property
    def slot_array(self) -> np.ndarray:
        """``(F, N, 2)`` float64 the formations' slots, widest first (the compiled kernels' input)."""
        return self._stacked

    @property
    def sorted_slots(self) -> np.ndarray:
        """``(F, 2, N)`` float64 each formation's centred slot x and y coordinates, each sorted
        (the marginal bound of :func:`closest_label_free`)."""
        return self._sorted

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.formations]

    @property
    def widest(self) -> Formation:
        return self.formations[0]

    def __len__(self) -> int:
        return len(self.formations)

    def __iter__(self):
        return iter(self.formations)

    @property
    def aliases(self) -> list[str]:
        """The other keys that name a formation here (``"triangle"``, ``"square"``, ``"k3"``...)."""
        return sorted(k for k in self._by_name if k not in self.names)

    def __getitem__(self, key: str | int) -> Formation:
        """By name (``"line"``, ``"k3"``) or by generated type ``k`` (an int)."""
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            key = f"k{int(key)}"
        try:
            return self._by_name[key]
        except KeyError:
            raise KeyError(f"no formation {key!r} in the library; known: {sorted(self._by_name)}") from None

    def __contains__(self, key: object) -> bool:
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            key = f"k{int(key)}"
        return key in self._by_name

    def widest_fitting(self, free_width: float, clearance: float = 0.0) -> Formation:
        """The widest formation with ``width + clearance <= free_width`` (else the narrowest)."""
        for f in self.formations:
            if f.width + clearance <= free_width:
                return f
        return self.formations[-1]


@nb.njit(cache=True, inline="always")
def _add_row(cost, i, u, v, p, way, minv, used):  # pragma: no cover - compiled
    """Add row ``i`` (from 1) to the assignment ``p`` (``p[j]``: the row in column j, 0 for
    none; both from 1) by a shortest augmenting path in the reduced costs
    ``cost[r - 1, j - 1] - u[r] - v[j]``, updating the potentials ``u``, ``v``; ``way``,
    ``minv`` and ``used`` are ``(n + 1,)`` work arrays."""
    n = cost.shape[0]
    p[0] = i
    j0 = 0
    minv[:] = np.inf
    used[:] = False
    while True:
        used[j0] = True
        i0 = p[j0]
        delta = np.inf
        j1 = 0
        for j in range(1, n + 1):
            if not used[j]:
                cur = cost[i0 - 1, j - 1] - u[i0] - v[j]
                if cur < minv[j]:
                    minv[j] = cur
                    way[j] = j0
                if minv[j] < delta:
                    delta = minv[j]
                    j1 = j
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


@nb.njit(cache=True)
def _assignment_cost(cost):  # pragma: no cover - compiled
    """Minimum total of a square cost matrix over permutations (Hungarian, O(n^3))."""
    n = cost.shape[0]
    u = np.zeros(n + 1)
    v = np.zeros(n + 1)
    p = np.zeros(n + 1, np.int64)
    way = np.zeros(n + 1, np.int64)
    minv = np.empty(n + 1)
    used = np.empty(n + 1, np.bool_)
    for i in range(1, n + 1):
        _add_row(cost, i, u, v, p, way, minv, used)
    total = 0.0
    for j in range(1, n + 1):
        total += cost[p[j] - 1, j - 1]
    return total


_EPS = float(np.finfo(np.float64).eps)


@nb.njit(cache=True)
def _assignment_cost_warm(cost, duals, cols):  # pragma: no cover - compiled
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
    for i in range(1, n + 1):
        if matched[i]:
            continue
        _add_row(cost, i, u, v, p, way, minv, used)
    total = 0.0
    shift = v[1:].mean()  # potentials only fall; a common shift keeps them near zero (and optimal)
    for j in range(1, n + 1):
        total += cost[p[j] - 1, j - 1]
        duals[j - 1] = v[j] - shift
        cols[p[j] - 1] = j - 1
    return total


@nb.njit(cache=True, inline="always")
def _centred_cost(px, py, slots, c, s, cost):  # pragma: no cover - compiled
    """``cost[i, j]``: squared distance from centred robot i (``px``, ``py``) to slot j of
    ``slots (N, 2)``, centred and turned by the heading whose cosine and sine are ``c``, ``s``."""
    n = px.shape[0]
    mx = slots[:, 0].mean()
    my = slots[:, 1].mean()
    for j in range(n):
        sx, sy = slots[j, 0] - mx, slots[j, 1] - my
        tx, ty = c * sx - s * sy, s * sx + c * sy
        for i in range(n):
            cost[i, j] = (px[i] - tx) ** 2 + (py[i] - ty) ** 2


@nb.njit(cache=True)
def _label_free_errors(positions, slots, heading):  # pragma: no cover - compiled
    n = positions.shape[0]
    c, s = np.cos(heading), np.sin(heading)
    px = positions[:, 0] - positions[:, 0].mean()
    py = positions[:, 1] - positions[:, 1].mean()
    out = np.empty(slots.shape[0])
    cost = np.empty((n, n))
    for f in range(slots.shape[0]):
        _centred_cost(px, py, slots[f], c, s, cost)
        out[f] = np.sqrt(_assignment_cost(cost) / n)
    return out


def sorted_centred(slots: np.ndarray) -> np.ndarray:
    """``(F, 2, N)``: each formation's slots ``(F, N, 2)`` centred, their x and their y
    coordinates each sorted (the marginal bound of :func:`closest_label_free`)."""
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
        _centred_cost(px, py, slots[cand[j]], c, s, cost)
        if best_j >= 0:
            # a lower bound of the assignment's total, the dual one of the shape's last potentials
            # v (zero at first): with u_i the least c_ij - v_j, sum u + sum v <= the total of
            # every assignment (weak duality); skipped with a margin for its rounding
            v = duals[cand[j]]
            v_max = np.abs(v).max()
            lb, scale = 0.0, 0.0
            for i in range(n):
                m = np.inf
                for jj in range(n):
                    m = min(m, cost[i, jj] - v[jj])
                lb += m + v[i]
                scale += abs(m) + abs(v[i]) + 2.0 * v_max
            # less a bound of its rounding (each difference and each partial sum, a few ulps of
            # the magnitudes summed), so that it bounds the total as the solver sums it
            lb -= 8.0 * n * _EPS * scale
            if lb > 0.0 and np.sqrt(lb / n) > best_err * (1.0 + 1e-9):
                continue
        err = np.sqrt(_assignment_cost_warm(cost, duals[cand[j]], cols[cand[j]]) / n)
        if err < best_err or (err == best_err and j < best_j):
            best_err, best_j = err, j
    return best_j, best_err


def warm_start(formations: int, robots: int) -> tuple[np.ndarray, np.ndarray]:
    """The empty warm start of :func:`closest_label_free`: zero potentials, no columns,
    ``(formations, robots)`` each."""
    return np.zeros((formations, robots)), np.full((formations, robots), -1, np.int64)


def closest_label_free(positions: np.ndarray, library: FormationLibrary, cand: np.ndarray, heading: float, first: int = -1,
                       warm: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[int, float]:
    """The candidate formation with the least :func:`label_free_error`: ``(j, error)``, ``j``
    an index into ``cand`` (indices of ``library``'s formations), error in m.

    What ``np.argmin`` picks from :func:`label_free_errors` over ``cand`` (the first of equal
    errors), and the same error bit for bit, but without solving the assignments that cannot
    win: a formation is skipped when a lower bound of its error, less a bound of the bound's
    own rounding, exceeds the best error found.  The bounds: the marginal one, the team's and
    the formation's coordinates matched axis by axis in the formation's frame
    (:func:`_marginal_bounds`, O(N)), then the dual bound of the formation's last potentials
    (weak duality; the row minima with no potentials yet).  ``first`` (a formation index, e.g.
    the last closest) is evaluated first, for a tight bound early, then the others in
    increasing marginal bound, so the search stops at the first one that bound rules out.

    ``warm``: ``(duals (F, N) float64, cols (F, N) int64)`` for the library's ``F`` formations,
    from :func:`warm_start` and kept between calls on the same team: each assignment starts
    from that formation's last solution (:func:`_assignment_cost_warm`) and leaves its own
    there.  None: a cold start.  The result is that of the cold solves wherever each
    formation's optimal assignment wins by more than rounding (see
    :func:`_assignment_cost_warm` for a near-tie within rounding).
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    duals, cols = warm_start(len(library), positions.shape[0]) if warm is None else warm
    j, err = _closest_label_free(positions, library._stacked, library._sorted, np.ascontiguousarray(cand, dtype=np.int64),
                                 float(heading), int(first), duals, cols)
    return int(j), float(err)


@nb.njit(cache=True)
def mean_heading(headings):  # pragma: no cover - compiled
    """Circular mean of headings ``(N,)``, rad."""
    sx, sy = 0.0, 0.0
    for t in headings:
        sx += np.cos(t)
        sy += np.sin(t)
    return np.arctan2(sy, sx)


def label_free_errors(positions: np.ndarray, library: FormationLibrary, heading: float) -> np.ndarray:
    """:func:`label_free_error` against every formation of ``library`` at once, ``(F,)`` metres."""
    return _label_free_errors(np.ascontiguousarray(positions, dtype=np.float64), library._stacked, float(heading))


def label_free_error(positions: np.ndarray, formation: Formation, heading: float) -> float:
    """RMS slot error (m) of a team against a formation, ignoring which robot holds which slot.

    The formation is rotated to ``heading`` (the team's direction of motion) and centred on the
    team's centroid; robots are matched to slots by an optimal assignment of squared distances.

    Args:
        positions: ``(N, 2)`` robot positions.
        formation: the target shape (N slots).
        heading: formation orientation, radians.
    """
    p = np.ascontiguousarray(positions, dtype=np.float64)
    return float(_label_free_errors(p, formation.slots[None].astype(np.float64), float(heading))[0])
