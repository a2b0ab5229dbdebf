"""Policies by name: a registry of entry-point strings, as Gymnasium's env registry is.

The core lists every shipped policy without importing it: an entry names a factory as
``"package.module:attribute"`` and is resolved only when :func:`make_policy` is called.

=========================  ===================================================================
key                        policy
=========================  ===================================================================
``deform``                 the DEFORM expert: the paper's method (Table I) with our robustness
                           switches (ways on the obstacle memory, stall recovery, hard d_safe)
``deform-literal``         the paper's method as written, without our robustness switches
``deform-released``        the expert with the authors' released parameter values
``deform-no-reconfig``     ablation: no width-driven formation switching
``deform-no-assign``       ablation: fixed slots, no optimal-transport assignment
``deform-no-refine``       ablation: no refined local goal (Eq. 4 off)
``deform-leader``          variant: theta* measured from the leader (the paper's rule)
``park``                   Park-style PSO formation control (a reconstruction)
``quan``                   Quan-style trajectory optimisation with the Laplacian cost
``convex-region``          Alonso-Mora-style template fit in a convex free region
``orca``                   virtual structure + ORCA
``path-follower``          pure pursuit of the guidance path, no formation
``random``                 uniformly random actions, seeded
``sb3:PATH.zip``           a trained stable-baselines3 model
``pretrained:NAME``        a shipped model or ensemble, e.g. ``pretrained:corridor``
``safe:KEY``               any of these behind the safety filter, e.g. ``safe:pretrained:corridor``
``rllib:DIR``              an RLlib checkpoint of ``deform train rllib`` (the separate RLlib install)
``package.module:name``    a user's own factory (anything with ``reset`` and ``act``)
=========================  ===================================================================

Options the experiments need are passed through: ``make_policy("park",
target_formation="triangle")`` gives the policy that forms and holds a triangle (Table II).
A policy that does not take an option says so in a ``ValueError``.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass, field
from typing import Any

__all__ = ["PolicyEntry", "register_policy", "registered_policies", "registered_prefixes", "make_policy", "load_entry_point"]


@dataclass(frozen=True)
class PolicyEntry:
    """One registered policy.

    Attributes:
        key: the registry key (or prefix, for entries that take a path: ``sb3``, ``pretrained``).
        entry_point: ``"package.module:attribute"`` of the factory (a class or a function;
            dotted attributes such as ``Class.method`` are allowed).
        kwargs: fixed keyword arguments of the factory.
        description: one line for listings.
        takes_argument: the key is a prefix; the text after ``prefix:`` is the first argument.
        argument: for a prefix, the argument's name in listings (``PATH.zip`` in ``sb3:PATH.zip``).
    """

    key: str
    entry_point: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    takes_argument: bool = False
    argument: str = ""

    @property
    def usage(self) -> str:
        """How a key names this entry: ``deform``, or ``sb3:PATH.zip`` for a prefix."""
        return f"{self.key}:{self.argument or 'ARG'}" if self.takes_argument else self.key


_REGISTRY: dict[str, PolicyEntry] = {}


def register_policy(key: str, entry_point: str, description: str = "", takes_argument: bool = False, argument: str = "",
                    **kwargs: Any) -> None:
    """Add (or replace) a registry entry; see :class:`PolicyEntry`."""
    if ":" not in entry_point:
        raise ValueError(f"policy {key!r}: entry point must look like 'package.module:factory', got {entry_point!r}")
    _REGISTRY[key] = PolicyEntry(key, entry_point, dict(kwargs), description, takes_argument, argument)


def registered_policies() -> dict[str, PolicyEntry]:
    """Every plain key (not the ``sb3:``/``pretrained:`` prefixes) and its entry."""
    return {k: e for k, e in _REGISTRY.items() if not e.takes_argument}


def registered_prefixes() -> dict[str, PolicyEntry]:
    """Every prefix (``sb3``, ``pretrained``, ``safe``, ``rllib``, ...) and its entry."""
    return {k: e for k, e in _REGISTRY.items() if e.takes_argument}


def load_entry_point(entry_point: str) -> Any:
    """The object ``"package.module:attr[.attr]"`` names; ValueError if it cannot be loaded."""
    mod, _, attr = entry_point.partition(":")
    try:
        obj: Any = importlib.import_module(mod)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as e:
        raise ValueError(f"cannot load {attr!r} from {mod!r}: {e}") from None
    return obj


def _call(key: str, factory: Any, args: tuple, kwargs: dict[str, Any], options: dict[str, Any]) -> Any:
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):  # pragma: no cover - builtins
        sig = None
    if sig is not None and options:
        takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
        unknown = [o for o in options if o not in sig.parameters and not takes_any]
        if unknown:
            raise ValueError(f"policy {key!r} does not take the option(s) {', '.join(unknown)}")
    return factory(*args, **kwargs, **options)


def make_policy(key: str, **options: Any) -> Any:
    """A new policy for a registry key, ``sb3:PATH``, ``pretrained:NAME`` or ``module:factory``.

    Args:
        key: see the module docstring.
        **options: passed to the factory (e.g. ``target_formation="triangle"``).

    Raises:
        ValueError: an unknown key, an option the policy does not take, or a ``module:factory``
            that cannot be loaded or does not give an object with ``reset`` and ``act``.
    """
    if key in _REGISTRY and not _REGISTRY[key].takes_argument:
        e = _REGISTRY[key]
        return _call(key, load_entry_point(e.entry_point), (), e.kwargs, options)
    prefix, sep, rest = key.partition(":")
    if sep and prefix in _REGISTRY and _REGISTRY[prefix].takes_argument:
        e = _REGISTRY[prefix]
        return _call(key, load_entry_point(e.entry_point), (rest,), e.kwargs, options)
    if sep:
        try:
            factory = load_entry_point(key)
        except ValueError as err:
            raise ValueError(f"policy {key!r}: {err}") from None
        pol = _call(key, factory, (), {}, options)
        for m in ("reset", "act"):
            if not callable(getattr(pol, m, None)):
                raise ValueError(f"policy {key!r}: the object has no {m}() method")
        return pol
    known = ", ".join(sorted(registered_policies()))
    forms = ", ".join(f"'{e.usage}'" for e in registered_prefixes().values())
    raise ValueError(f"unknown policy {key!r}; known: {known} (or {forms}, 'module:factory')")


# ---------------------------------------------------------------------------------- shipped
_EXPERT = "deform_policies.deform:DeformPolicy.from_profile"
register_policy("deform", _EXPERT, "the DEFORM expert: the paper's method (Table I) with our robustness switches", profile="paper")
register_policy("deform-literal", _EXPERT, "the paper's method as written, without our robustness switches", profile="paper_literal")
register_policy("deform-released", _EXPERT, "the expert with the authors' released parameter values", profile="released_code")
register_policy("deform-no-reconfig", _EXPERT, "ablation: no width-driven formation switching", profile="no_reconfiguration")
register_policy("deform-no-assign", _EXPERT, "ablation: fixed slots, no optimal-transport assignment", profile="no_assignment")
register_policy("deform-no-refine", _EXPERT, "ablation: no refined local goal (Eq. 4 off)", profile="no_refinement")
register_policy("deform-leader", _EXPERT, "variant: the formation heading measured from the leader (the paper's rule)", profile="leader_heading")
register_policy("park", "deform_baselines.park:ParkPolicy", "Park-style PSO formation control")
register_policy("quan", "deform_baselines.quan:QuanPolicy", "Quan-style trajectory optimisation, Laplacian similarity cost")
register_policy("convex-region", "deform_baselines.convex_region:ConvexRegionPolicy", "template fit in a convex free region")
register_policy("orca", "deform_baselines.orca:OrcaPolicy", "virtual structure + ORCA")
register_policy("path-follower", "deform_policies.path_follower:PathFollower", "pure pursuit of the guidance path")
register_policy("random", "deform_policies.random_policy:RandomPolicy", "uniformly random actions, seeded")
register_policy("sb3", "deform_policies.learned:SB3Policy", "a trained stable-baselines3 model: sb3:PATH.zip", takes_argument=True,
                argument="PATH.zip")
register_policy("pretrained", "deform_policies.learned:pretrained_policy", "a shipped model or ensemble: pretrained:NAME", takes_argument=True,
                argument="NAME")
register_policy("mean", "deform_policies.learned:mean_policy", "the mean action of several learned models: mean:KEY,KEY (sb3: or pretrained: keys)",
                takes_argument=True, argument="KEY,KEY")
register_policy("safe", "deform_policies.safety:safe_policy", "any policy behind the safety filter: safe:KEY (e.g. safe:pretrained:corridor)",
                takes_argument=True, argument="KEY")
register_policy("rllib", "deform_train.rllib:RLlibPolicy", "an RLlib checkpoint of deform train rllib: rllib:DIR (needs the RLlib install)",
                takes_argument=True, argument="DIR")
