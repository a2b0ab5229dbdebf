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

import numpy as np

from .geometry import rotate
from .label_free import _closest_label_free, _label_free_errors, mean_heading, sorted_centred, warm_start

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


# ---------------------------------------------------------------------------- label-free errors
def closest_label_free(positions: np.ndarray, library: FormationLibrary, cand: np.ndarray, heading: float, first: int = -1,
                       warm: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[int, float]:
    """The candidate formation with the least :func:`label_free_error`: ``(j, error)``, ``j``
    an index into ``cand`` (indices of ``library``'s formations), error in m.

    What ``np.argmin`` picks from :func:`label_free_errors` over ``cand`` (the first of equal
    errors), and the same error bit for bit, but without solving the assignments that cannot
    win: a formation is skipped when a lower bound of its error, less a bound of the bound's
    own rounding, exceeds the best error found.  The bounds: the marginal one, the team's and
    the formation's coordinates matched axis by axis in the formation's frame
    (:func:`.label_free._marginal_bounds`, O(N)), then the dual bound of the formation's last potentials
    (weak duality; the row minima with no potentials yet).  ``first`` (a formation index, e.g.
    the last closest) is evaluated first, for a tight bound early, then the others in
    increasing marginal bound, so the search stops at the first one that bound rules out; and a
    shape that is solved stops solving once its dual objective shows it cannot beat the best
    error found (:func:`.label_free._assignment_cost_warm`'s ``limit``).

    ``warm``: ``(duals (F, N) float64, cols (F, N) int64)`` for the library's ``F`` formations,
    from :func:`warm_start` and kept between calls on the same team: each assignment starts
    from that formation's last solution (:func:`.label_free._assignment_cost_warm`) and leaves its own
    there.  None: a cold start.  The result is that of the cold solves wherever each
    formation's optimal assignment wins by more than rounding (see
    :func:`.label_free._assignment_cost_warm` for a near-tie within rounding).
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    duals, cols = warm_start(len(library), positions.shape[0]) if warm is None else warm
    j, err = _closest_label_free(positions, library._stacked, library._sorted, np.ascontiguousarray(cand, dtype=np.int64),
                                 float(heading), int(first), duals, cols)
    return int(j), float(err)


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
