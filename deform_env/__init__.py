"""deform-env: adaptive formation reconfiguration of multi-robot teams in confined 2-D worlds.

The core of the project: a PettingZoo parallel environment on pymunk
(``deform_env.parallel_env``), the worlds of the DEFORM paper (RA-L 2025) and generated ones,
the metrics, the :class:`Policy` contract, the policy registry and the one episode loop
(:func:`rollout`).  It imports none of the layers built on it (``deform_policies``,
``deform_baselines``, ``deform_train``, ``deform_lab``); it names their policies and the
single-learner view by entry-point strings, resolved only when used.

Registered three ways:

* ``deform_env.formation_v0.{env, parallel_env, raw_env}``;
* PettingZoo's registry: ``pettingzoo.make("parallel", "deform/Corridor-v0")`` (and ``"aec"``);
* many worlds in one process: :class:`deform_env.vector.VectorFormationEnv` (B worlds
  stepped together, Gymnasium ``VectorEnv``-style);
* Gymnasium: ``gymnasium.make("deform_env/Corridor-v0")`` — joint control of the team
  (:class:`deform_env.wrappers.JointControlEnv`), and ``"deform_env/CorridorSingle-v0"`` — one
  robot learns among expert teammates (``deform_lab.single_learner.SingleLearnerEnv``).
"""

from __future__ import annotations

from .env import FormationParallelEnv
from .formation_v0 import env, parallel_env, raw_env
from .formations import Formation, FormationLibrary
from .policy import FormationTarget, Policy
from .registry import make_policy, register_policy, registered_policies
from .rollout import Episode, rollout
from .scenarios import SCENARIO_NAMES, Scenario, ScenarioError, load_scenario_file
from .spec import TeamSpec
from .vector import VectorFormationEnv

__version__ = "0.5.0"

__all__ = [
    "FormationParallelEnv",
    "Formation",
    "FormationLibrary",
    "FormationTarget",
    "Policy",
    "Episode",
    "Scenario",
    "ScenarioError",
    "SCENARIO_NAMES",
    "TeamSpec",
    "VectorFormationEnv",
    "env",
    "parallel_env",
    "raw_env",
    "load_scenario_file",
    "make_policy",
    "register_policy",
    "registered_policies",
    "registered_ids",
    "rollout",
]


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


def registered_ids() -> dict[str, tuple[str, str]]:
    """Scenario name -> (PettingZoo id, Gymnasium id)."""
    return {n: (f"deform/{_camel(n)}-v0", f"deform_env/{_camel(n)}-v0") for n in SCENARIO_NAMES}


def _register() -> None:
    import gymnasium
    import pettingzoo

    for name, (pz_id, gym_id) in registered_ids().items():
        if pz_id not in pettingzoo.parallel_registry:
            pettingzoo.register("parallel", pz_id, entry_point="deform_env.formation_v0:parallel_env", kwargs={"scenario": name})
            pettingzoo.register("aec", pz_id, entry_point="deform_env.formation_v0:env", kwargs={"scenario": name})
        if gym_id not in gymnasium.registry:
            gymnasium.register(gym_id, entry_point="deform_env.wrappers:JointControlEnv", kwargs={"scenario": name})
        single = gym_id.replace("-v0", "Single-v0")
        if single not in gymnasium.registry:
            gymnasium.register(single, entry_point="deform_lab.single_learner:SingleLearnerEnv", kwargs={"scenario": name})


_register()
