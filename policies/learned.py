"""Trained stable-baselines3 models as team policies: ``sb3:PATH.zip`` and ``pretrained:NAME``.

One shared network acts for every robot on the robot's ego-centric features
(:func:`deform_policies.features.ego_features`) — the parameter-sharing setting it was trained
in.  Deterministic actions by default (the Gaussian's mean, clipped to [-1, 1]), computed in
numpy (:class:`~deform_policies.encoders.NumpyActor`: the same layers without torch's
per-operation overhead).  The network is SB3's MLP
or the DeepSets :class:`~deform_policies.encoders.TeamEncoder`.

The model's ``.json`` sidecar (written by ``deform train``) names the feature map it was
trained on (``"ego-v1"`` or ``"ego-v2"``, :data:`~deform_policies.features.FEATURE_MAPS`), and
the policy computes that map (a fresh one per episode, at ``reset``); loading refuses a model
whose map this version does not know, or one with no sidecar unless ``features`` is given
explicitly.

``pretrained:NAME`` is a model shipped in ``deform_policies/pretrained/``: ``NAME.zip`` with its
``NAME.json`` (training command, seed, data), or, where ``NAME.json`` lists ``"members"``, the
ensemble of those shipped models.  ``pretrained:corridor`` is the mean of ``corridor-1``,
``corridor-2`` and ``corridor-3``, ``pretrained:general`` that of ``general-1`` and
``general-2``; each member is a key of its own (``pretrained:corridor-1``).

``mean:KEY,KEY[,...]`` (:class:`EnsemblePolicy`) acts with the mean of several such models'
deterministic actions: an ensemble of fits, whose outcome varies less than one fit's
(``docs/lab_notes/ensembles``).  Members that take the same feature map share one
computation of it per step.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from deform_env.policy import Policy
from deform_env.spec import TeamSpec

from .features import FEATURE_MAPS, FEATURES, FeatureMap, feature_map, feature_size

__all__ = ["SB3Policy", "EnsemblePolicy", "PRETRAINED_DIR", "pretrained_names", "pretrained_info", "pretrained_path", "pretrained_policy", "mean_policy"]

PRETRAINED_DIR = Path(__file__).with_name("pretrained")


def pretrained_names() -> list[str]:
    """The names ``pretrained:NAME`` accepts: every shipped model and every shipped ensemble."""
    return sorted({p.stem for p in PRETRAINED_DIR.glob("*.zip")} | {p.stem for p in PRETRAINED_DIR.glob("*.json") if "members" in json.loads(p.read_text())})


def pretrained_info(name: str) -> dict:
    """The sidecar of the shipped model or ensemble ``name`` (how it was made); ValueError
    naming the available ones if unknown."""
    side = PRETRAINED_DIR / f"{name}.json"
    if name not in pretrained_names():
        raise ValueError(f"no pretrained model {name!r}; shipped: {', '.join(pretrained_names()) or 'none'}")
    return json.loads(side.read_text()) if side.exists() else {}


def pretrained_path(name: str) -> Path:
    """The ``.zip`` of the shipped model ``name`` (an ensemble has none: its members do);
    ValueError naming the available ones if unknown."""
    path = PRETRAINED_DIR / f"{name}.zip"
    if not path.exists():
        members = pretrained_info(name).get("members")
        raise ValueError(f"pretrained:{name} is an ensemble of {', '.join(members)}: it has no single model file" if members else
                         f"no pretrained model {name!r}; shipped: {', '.join(pretrained_names()) or 'none'}")
    return path


class SB3Policy(Policy):
    """A saved SB3 model (PPO, or a behaviour-cloned PPO network) acting for the team.

    Args:
        path: the model's ``.zip``.
        deterministic: act with the mean action (default) rather than a sample; the sample is
            seeded by ``reset(spec, seed)``.
        features: the feature map the model takes, when it has no ``.json`` sidecar to say so
            (default: read from the sidecar).

    Raises:
        ValueError: no such file, or a model made for another feature map.
    """

    def __init__(self, path: str | Path, deterministic: bool = True, features: str | None = None) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise ValueError(f"sb3 policy: no model file {str(self.path)!r}")
        side = self.path.with_suffix(".json")
        self.info = json.loads(side.read_text()) if side.exists() else {}
        tag = self.info.get("features", features)
        if tag is None:
            raise ValueError(f"sb3 policy {self.path.name}: no sidecar {side.name} names its feature map; "
                             f"pass features={FEATURES!r} if it was trained on this project's features")
        if tag not in FEATURE_MAPS:
            raise ValueError(f"sb3 policy {self.path.name}: trained on features {tag!r}, this version computes {', '.join(map(repr, FEATURE_MAPS))}")
        self.features = str(tag)
        from stable_baselines3 import PPO

        self.model = PPO.load(self.path, device="cpu")
        self.deterministic = deterministic
        from .encoders import NumpyActor

        self.actor = NumpyActor(self.model.policy) if deterministic else None
        self.spec: TeamSpec | None = None
        self.fmap: FeatureMap | None = None

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        f = feature_size(spec)
        want = int(self.model.observation_space.shape[0])
        if f != want:
            raise ValueError(f"sb3 policy {self.path.name}: the model takes {want} features, this team gives {f} "
                             f"({spec.num_robots} robots, {spec.layout.lidar_rays} lidar and {spec.layout.depth_rays} depth rays); "
                             f"it was trained for {self.info.get('num_robots', '?')} robots")
        self.spec = spec
        self.fmap = feature_map(self.features, spec)
        if not self.deterministic:
            self.model.set_random_seed(0 if seed is None else int(seed))

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        spec, fmap = self.spec, self.fmap
        if spec is None or fmap is None:
            raise RuntimeError("SB3Policy.act() before reset(spec)")
        agents = [a for a in spec.agents if a in observations]
        feats = fmap(np.stack([observations[a] for a in agents]), [spec.agents.index(a) for a in agents])
        if self.actor is not None:
            act = self.actor(feats)
        else:
            act, _ = self.model.predict(feats, deterministic=False)
        return {a: np.clip(act[i], -1.0, 1.0).astype(np.float32) for i, a in enumerate(agents)}


def pretrained_policy(name: str, deterministic: bool = True) -> SB3Policy | EnsemblePolicy:
    """The shipped model or ensemble ``name`` (``pretrained:NAME``) as a team policy.

    Raises:
        ValueError: no such model, or ``deterministic=False`` for an ensemble (it acts with its
            members' mean actions only).
    """
    members = pretrained_info(name).get("members")
    if not members:
        return SB3Policy(pretrained_path(name), deterministic=deterministic)
    if not deterministic:
        raise ValueError(f"pretrained:{name} is an ensemble ({', '.join(members)}): it acts with the mean of its members' deterministic actions only")
    return EnsemblePolicy([SB3Policy(pretrained_path(m)) for m in members], name=f"pretrained:{name}")


class EnsemblePolicy(Policy):
    """The mean of several learned team policies' deterministic actions.

    Each step every member's network acts on the same observations; the team's action for a
    robot is the mean of the members' actions for it (each already clipped to [-1, 1]), so an
    ensemble of one model acts exactly as that model.  The feature map is computed once per
    step for all members that take it (the members' maps keep no state between steps), and
    members of one architecture run as one stacked network
    (:class:`~deform_policies.encoders.StackedActors`: each member's actions are those of its
    own network, bit for bit, in one pass for all).

    Args:
        members: at least one :class:`SB3Policy` with deterministic actions.
        name: what ``repr`` calls the ensemble (default: its members' file names).

    Raises:
        ValueError: no member, a member that is not a deterministic :class:`SB3Policy`.
    """

    def __init__(self, members: list[SB3Policy], name: str | None = None) -> None:
        from .encoders import StackedActors

        members = list(members)
        if not members:
            raise ValueError("an ensemble needs at least one member")
        for m in members:
            if not isinstance(m, SB3Policy) or m.actor is None:
                raise ValueError(f"ensemble member {m!r} is not a learned model with deterministic actions (sb3:PATH or pretrained:NAME)")
        self.members = members
        self.name = name
        # members that share a feature map and a network shape run as one stacked network
        self.groups: list[tuple[str, list[int], StackedActors]] = []  # (feature map, member indices, their network)
        for i, m in enumerate(members):
            for g, (tag, idx, _) in enumerate(self.groups):
                if tag != m.features:
                    continue
                try:
                    self.groups[g] = (tag, idx + [i], StackedActors([members[j].actor for j in idx + [i]]))
                    break
                except ValueError:  # another architecture: try the next group
                    continue
            else:
                self.groups.append((m.features, [i], StackedActors([m.actor])))
        self.spec: TeamSpec | None = None

    def __repr__(self) -> str:
        return f"EnsemblePolicy({self.name or ', '.join(m.path.name for m in self.members)})"

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        for m in self.members:
            m.reset(spec, seed)
        self.spec = spec

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        spec = self.spec
        if spec is None:
            raise RuntimeError("EnsemblePolicy.act() before reset(spec)")
        agents = [a for a in spec.agents if a in observations]
        obs = np.stack([observations[a] for a in agents])
        idx = [spec.agents.index(a) for a in agents]
        feats: dict[str, np.ndarray] = {}
        acts = np.empty((len(self.members), len(agents), 2), np.float32)
        for tag, members, net in self.groups:
            f = feats.get(tag)
            if f is None:
                f = feats[tag] = self.members[members[0]].fmap(obs, idx)
            acts[members] = np.clip(net(f), -1.0, 1.0)
        mean = np.mean(acts, axis=0).astype(np.float32)  # (k, 2): robot by robot
        return {a: mean[i] for i, a in enumerate(agents)}


def mean_policy(keys: str) -> EnsemblePolicy:
    """The registry's ``mean:KEY,KEY[,...]``: the mean of the learned policies ``KEY``
    (``sb3:PATH`` or ``pretrained:NAME``, comma-separated)."""
    from deform_env.registry import make_policy

    parts = [k.strip() for k in keys.split(",") if k.strip()]
    if not parts:
        raise ValueError("mean:KEY,KEY needs the keys of learned policies, e.g. mean:pretrained:corridor,sb3:models/other.zip")
    return EnsemblePolicy([make_policy(k) for k in parts])
