"""Formation selection from the feasible width, with hysteresis.

The widest library formation whose width plus ``margin`` fits the width w_c* is the candidate.
Shrinking is immediate (it may skip several shapes).  Expanding goes one shape at a time, and
only when (a) the formation has converged (formation error below ``converged_bias``) and (b)
the wider shape has fitted for ``expand_hold_s`` seconds without a break.  The two different
conditions are the hysteresis: a width that flickers around a threshold shrinks the formation
once and does not expand it again until the space has really opened up.

The width that decides an expansion may be a different one from the width that decides a
shrink (``expand_width`` of :meth:`FormationSelector.update`): the shape stage passes the
narrowest width still under the team (:class:`NarrowTrail`), so a team does not widen while its
tail is still in the neck its leader has just left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deform_env.formations import FormationLibrary

__all__ = ["FormationSelector", "NarrowTrail"]


@dataclass
class FormationSelector:
    """Stateful width -> formation rule (see module docstring).

    Attributes:
        library: the formation library.
        current: name of the current formation.
        margin: m.
        expand_hold_s: s.
        converged_bias: m.
    """

    library: FormationLibrary
    current: str
    margin: float = 0.3
    expand_hold_s: float = 2.0
    converged_bias: float = 0.4
    _held: float = 0.0

    def fits(self, name: str, width: float) -> bool:
        return self.library[name].width + self.margin <= width + 1e-9

    def update(self, width: float, bias: float, dt: float, allow_expand: bool = True, expand_width: float | None = None) -> bool:
        """Feed one width measurement (m); returns True if the formation changed.  With
        ``allow_expand=False`` it may only shrink (and the expansion clock restarts);
        ``expand_width`` (m, default ``width``) is the width a wider formation must fit."""
        forms = self.library.formations
        idx = next(k for k, f in enumerate(forms) if f.name == self.library[self.current].name)
        if not self.fits(self.current, width):
            narrower = [f for f in forms[idx + 1 :] if self.fits(f.name, width)]
            new = narrower[0] if narrower else forms[-1]
            self._held = 0.0
            if new.name != forms[idx].name:
                self.current = new.name
                return True
            return False
        wide = width if expand_width is None else min(width, expand_width)
        if idx > 0 and allow_expand and self.fits(forms[idx - 1].name, wide):
            self._held += dt
            if self._held >= self.expand_hold_s - 1e-9 and bias <= self.converged_bias:
                self.current = forms[idx - 1].name
                self._held = 0.0
                return True
        else:
            self._held = 0.0
        return False


class NarrowTrail:
    """The widths the leader measured, each with the band it was measured on, for as long as the
    team is still on that band (ours; ``SelectionConfig.tail_clear``).

    The leader's width check (Eq. 3) looks along the segment from the leader to its look-ahead
    point.  When the leader leaves a neck, it measures open space, while the robots behind it
    are still in the neck: a formation that widens then pulls them against the walls (12 robots
    in ``corridor``: the team widened at the funnel's end and stalled there for 40 s).  This
    keeps every measurement ``(segment, width)`` and answers the narrowest width whose segment
    some robot is still within ``width / 2 + reach`` of, so the team widens only once its last
    robot has left the neck by ``reach``.

    Args:
        reach: m (the expert uses the formation library's slot gap).
        keep: the most measurements kept (one per control step).
    """

    def __init__(self, reach: float, keep: int = 600) -> None:
        self.reach = float(reach)
        self.keep = int(keep)
        self.a = np.zeros((0, 2))
        self.b = np.zeros((0, 2))
        self.w = np.zeros(0)

    def add(self, start: np.ndarray, end: np.ndarray, width: float) -> None:
        """Record one measurement: the band from ``start (2,)`` to ``end (2,)`` is ``width`` m wide."""
        self.a = np.vstack([self.a, np.asarray(start, float)[None]])[-self.keep :]
        self.b = np.vstack([self.b, np.asarray(end, float)[None]])[-self.keep :]
        self.w = np.append(self.w, float(width))[-self.keep :]

    def under(self, positions: np.ndarray) -> float:
        """The narrowest recorded width (m) whose band some robot ``(N, 2)`` is still on (inf if none)."""
        if len(self.w) == 0:
            return float("inf")
        p = np.asarray(positions, float)
        d = self.b - self.a  # (M, 2)
        L2 = np.maximum((d * d).sum(1), 1e-12)
        rel = p[:, None, :] - self.a[None]  # (N, M, 2)
        t = np.clip((rel * d[None]).sum(2) / L2[None], 0.0, 1.0)
        dist = np.sqrt(((rel - t[..., None] * d[None]) ** 2).sum(2)).min(0)  # (M,)
        on = dist <= 0.5 * self.w + self.reach
        return float(self.w[on].min()) if np.any(on) else float("inf")
