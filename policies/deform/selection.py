"""Formation selection from the feasible width, with hysteresis.

The widest library formation whose width plus ``margin`` fits the width w_c* is the candidate.
Shrinking is immediate (it may skip several shapes).  Expanding goes one shape at a time, and
only when (a) the formation has converged (formation error below ``converged_bias``) and (b)
the wider shape has fitted for ``expand_hold_s`` seconds without a break.  The two different
conditions are the hysteresis: a width that flickers around a threshold shrinks the formation
once and does not expand it again until the space has really opened up.
"""

from __future__ import annotations

from dataclasses import dataclass

from deform_env.formations import FormationLibrary

__all__ = ["FormationSelector"]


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

    def update(self, width: float, bias: float, dt: float, allow_expand: bool = True) -> bool:
        """Feed one width measurement; returns True if the formation changed.  With
        ``allow_expand=False`` it may only shrink (and the expansion clock restarts)."""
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
        if idx > 0 and allow_expand and self.fits(forms[idx - 1].name, width):
            self._held += dt
            if self._held >= self.expand_hold_s - 1e-9 and bias <= self.converged_bias:
                self.current = forms[idx - 1].name
                self._held = 0.0
                return True
        else:
            self._held = 0.0
        return False
