"""Imitation of the DEFORM expert: behaviour cloning and DAgger — ``deform train bc|dagger``.

The ``imitation`` library is not used: its current release (1.0.1) pins ``gymnasium~=0.29`` and
``stable-baselines3~=2.2.1``, which conflict with this project's Gymnasium 1.x and SB3 2.x.  The
loop here is small:

* :func:`collect_demonstrations` runs expert episodes in worker processes
  (:func:`deform_env.rollout.rollout` with the :class:`~deform_env.rollout.RecordTeam` hook)
  and returns every robot's features (a feature map of :mod:`deform_policies.features`,
  ``ego-v1`` by default, run step by step over the episode) with the expert's action.
* :func:`behaviour_clone` fits the PPO ``MlpPolicy`` network — the very network PPO trains, so
  PPO can start from it — by maximising the log-likelihood of the expert's actions under the
  policy's Gaussian (mini-batch Adam).
* :func:`dagger` (Ross et al. 2011): each round the learner drives (its deterministic action,
  or the expert's with probability ``beta``, by :func:`beta_schedule`: :class:`DAggerMixture`;
  with ``safe`` the learner's actions go through the safety filter, as ``safe:`` deploys it),
  the expert — fed the same observations, so its own state follows the episode — labels every
  visited observation, the labels join the data set, and the network is trained again on all
  of it.  The learner episodes run in worker processes; the aggregated data set lives on disk
  (:class:`DemonstrationStore`, one shard per round), so a run resumes where it stopped.
* Seeds 900-999 are evaluation seeds and no demonstration or learner episode uses them
  (:mod:`deform_train.seeds`).

Everything is seeded: the same seed gives the same data and the same weights.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

from deform_env.env import FormationParallelEnv
from deform_env.parallel import parallel_map
from deform_env.policy import Policy
from deform_env.registry import make_policy
from deform_env.rollout import RecordTeam, rollout
from deform_env.spec import TeamSpec
from deform_policies.encoders import team_policy_kwargs
from deform_policies.features import FEATURE_MAPS, FEATURES, episode_features, feature_map
from deform_policies.safety import SafetyFilter

from .ppo import PPOSettings, build_ppo, resolve_features, write_sidecar
from .seeds import check_training_seeds, dagger_seed
from .vec_env import PettingZooVecEnv

__all__ = [
    "Demonstrations", "DemonstrationStore", "collect_demonstrations", "behaviour_clone", "action_error", "DAggerMixture", "dagger_rollout",
    "beta_schedule", "dagger", "train_bc", "train_dagger",
]


#: runs ``fn`` on every job in worker processes and returns the results in job order: ``mapper(fn, jobs, workers)``
Mapper = Callable[[Callable[[Any], Any], list, "int | None"], list]


class Demonstrations(dict):
    """``{"features": (M, F) float32, "actions": (M, 2) float32, "episode": (M,) int}``, and
    ``feature_map``: the name of the map that made the features (``"ego-v1"`` or ``"ego-v2"``)."""

    def __init__(self, *args: Any, feature_map: str = FEATURES, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.feature_map = feature_map

    @staticmethod
    def concat(parts: Iterable[Demonstrations]) -> Demonstrations:
        """One data set of ``parts`` (episode numbers renumbered).

        Raises:
            ValueError: the parts' features come from different feature maps.
        """
        parts = list(parts)
        maps = sorted({p.feature_map for p in parts})
        if len(maps) > 1:
            raise ValueError(f"demonstrations of different feature maps ({', '.join(maps)}) cannot be joined")
        off, eps = 0, []
        for p in parts:
            eps.append(p["episode"] + off)
            off += int(p["episode"].max()) + 1 if len(p["episode"]) else 0
        return Demonstrations(features=np.concatenate([p["features"] for p in parts]), actions=np.concatenate([p["actions"] for p in parts]), episode=np.concatenate(eps),
                              feature_map=maps[0] if maps else FEATURES)

    @property
    def samples(self) -> int:
        return len(self["actions"])

    def save(self, path: str | Path) -> Path:
        """Write the arrays to ``path`` (``.npz``, uncompressed), through a temporary file."""
        path = Path(path).with_suffix(".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, features=self["features"], actions=self["actions"], episode=self["episode"], feature_map=np.array(self.feature_map))
        os.replace(tmp, path)
        return path

    @staticmethod
    def load(path: str | Path) -> Demonstrations:
        """The arrays of ``path`` (a file without a ``feature_map`` entry predates ego-v2: ego-v1)."""
        with np.load(Path(path)) as z:
            fmap = str(z["feature_map"]) if "feature_map" in z.files else "ego-v1"
            return Demonstrations(features=z["features"], actions=z["actions"], episode=z["episode"], feature_map=fmap)


class DemonstrationStore:
    """DAgger's aggregated data set on disk: one ``.npz`` shard per part (``bc.npz``, ``round_001.npz``,
    ...) in ``directory``, so a run can stop and resume, and a later run reuses the data.

    Args:
        directory: where the shards live (created if missing).
        features: the feature map of every shard; :meth:`get` refuses a shard of another map.
    """

    def __init__(self, directory: str | Path, features: str = FEATURES) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.features = features

    def path(self, part: str) -> Path:
        return self.directory / f"{part}.npz"

    def has(self, part: str) -> bool:
        return self.path(part).exists()

    def put(self, part: str, demos: Demonstrations) -> None:
        if demos.feature_map != self.features:
            raise ValueError(f"the store {self.directory} holds {self.features} features, not {demos.feature_map}")
        demos.save(self.path(part))

    def get(self, part: str) -> Demonstrations:
        """The shard ``part``.

        Raises:
            ValueError: its features were made by another feature map than the store's.
        """
        d = Demonstrations.load(self.path(part))
        if d.feature_map != self.features:
            raise ValueError(f"{self.path(part)} holds {d.feature_map} features, this run uses {self.features}: "
                             f"give the run another data directory (--data)")
        return d

    def parts(self) -> list[str]:
        """Stored parts in order: ``bc`` first, then the rounds."""
        names = sorted(p.stem for p in self.directory.glob("*.npz") if not p.stem.endswith(".tmp"))
        return sorted(names, key=lambda n: (n != "bc", n))

    def all(self) -> Demonstrations:
        """Every stored part, aggregated."""
        return Demonstrations.concat(self.get(p) for p in self.parts())


def _env(scenario: str, num_robots: int, max_cycles: int | None) -> FormationParallelEnv:
    return FormationParallelEnv(scenario=scenario, num_robots=num_robots, max_cycles=max_cycles)


def demonstration(job: tuple) -> dict[str, np.ndarray]:
    """One expert episode ``(expert, scenario, seed, num_robots, max_cycles[, features])``: every
    robot's features (the map ``features``, default ego-v1) and the expert's action, step by step."""
    expert, scenario, seed, num_robots, max_cycles = job[:5]
    features = job[5] if len(job) > 5 else FEATURES
    env = _env(scenario, num_robots, max_cycles)
    rec = RecordTeam()
    rollout(env, make_policy(expert), seed, hooks=[rec])
    d = rec.arrays()
    return {"features": episode_features(features, env.team_spec, d["obs"], d["index"]), "actions": d["actions"]}


def collect_demonstrations(
    scenarios: list[str], seeds: Iterable[int], expert: str = "deform", num_robots: int = 4, workers: int | None = None, max_cycles: int | None = None,
    mapper: Mapper | None = None, features: str = FEATURES,
) -> Demonstrations:
    """The expert's (features, action) pairs on every (scenario, seed) episode, in that order,
    with the feature map ``features`` (:data:`~deform_policies.features.FEATURE_MAPS`).

    ``mapper(fn, jobs, workers)`` runs the episodes (default: worker processes on this machine,
    :func:`deform_env.parallel.parallel_map`; ``deform_lab.ray_backend.ray_map`` runs them as
    Ray tasks).

    Raises:
        ValueError: a seed is an evaluation seed (900-999, :mod:`deform_train.seeds`).
    """
    if features not in FEATURE_MAPS:
        raise ValueError(f"unknown feature map {features!r}; known: {', '.join(FEATURE_MAPS)}")
    seeds = check_training_seeds(seeds, "demonstration")
    jobs = [(expert, sc, int(k), num_robots, max_cycles, features) for sc in scenarios for k in seeds]
    parts = [Demonstrations(features=o["features"], actions=o["actions"], episode=np.full(len(o["actions"]), k), feature_map=features)
             for k, o in enumerate((mapper or parallel_map)(demonstration, jobs, workers))]
    return Demonstrations.concat(parts) if parts else Demonstrations(features=np.zeros((0, 0), np.float32), actions=np.zeros((0, 2), np.float32),
                                                                       episode=np.zeros(0, int), feature_map=features)


def action_error(model: PPO, demos: Demonstrations) -> float:
    """Mean squared error between the model's deterministic actions (clipped to [-1, 1]) and the
    demonstrated ones."""
    act, _ = model.predict(demos["features"], deterministic=True)
    return float(np.mean((np.clip(act, -1, 1) - demos["actions"]) ** 2))


def proximity_weights(spec: TeamSpec, features: np.ndarray, near: float = 0.6, factor: float = 1.0) -> np.ndarray:
    """Per-sample weights ``(M,)`` for :func:`behaviour_clone`: ``1 + factor`` where a teammate
    or a ray return (lidar or depth) is nearer than ``near`` m to the robot's centre, else 1.

    These are the states where an imitation error turns into a contact, so ``factor > 0`` buys
    precision there at the cost of precision in open space.  ``features``: ``(M, F)`` rows of
    :func:`~deform_policies.features.ego_features` for ``spec``'s layout.
    """
    f = np.atleast_2d(features)
    n, lay = spec.num_robots, spec.layout
    mates = f[:, 2 : 2 + 5 * (n - 1)].reshape(len(f), n - 1, 5)
    d_team = 3.0 * np.hypot(mates[..., 0], mates[..., 1]).min(axis=1)
    k = 2 + 5 * (n - 1) + 5
    d_ray = np.full(len(f), np.inf)
    if lay.lidar_rays:
        d_ray = np.minimum(d_ray, f[:, k : k + lay.lidar_rays].min(axis=1) * spec.lidar.range_max)
    if lay.depth_rays:
        k2 = k + lay.lidar_rays
        d_ray = np.minimum(d_ray, f[:, k2 : k2 + lay.depth_rays].min(axis=1) * spec.depth.range_max)
    return np.where((d_team < near) | (d_ray < near), 1.0 + factor, 1.0).astype(np.float32)


def behaviour_clone(model: PPO, demos: Demonstrations, epochs: int = 20, batch_size: int = 512, lr: float = 1e-3, seed: int = 0, ent_coef: float = 1e-3,
                    weights: np.ndarray | None = None, lr_final: float | None = None) -> list[float]:
    """Fit ``model.policy`` to the demonstrations (negative log-likelihood, each sample weighted
    by ``weights`` ``(M,)`` if given, e.g. :func:`proximity_weights`); returns the loss per epoch.

    Adam at learning rate ``lr``, constant, or with ``lr_final`` falling linearly from ``lr`` at
    the first batch to ``lr_final`` at the last (a fit that ends on small steps settles into its
    minimum instead of jittering around it)."""
    policy = model.policy
    policy.set_training_mode(True)
    gen = th.Generator().manual_seed(seed)
    x = th.as_tensor(demos["features"], dtype=th.float32)
    y = th.as_tensor(np.clip(demos["actions"], -1.0, 1.0), dtype=th.float32)
    wt = None if weights is None else th.as_tensor(np.asarray(weights, np.float32) / float(np.mean(weights)))
    if wt is not None and len(wt) != len(x):
        raise ValueError(f"behaviour_clone: {len(wt)} weights for {len(x)} samples")
    if lr_final is not None and not 0.0 <= lr_final <= lr:
        raise ValueError(f"behaviour_clone: lr_final must lie in [0, lr = {lr}], got {lr_final}")
    opt = th.optim.Adam(policy.parameters(), lr=lr)
    losses = []
    batches = epochs * -(-len(x) // batch_size)
    step = 0
    for _ in range(epochs):
        perm = th.randperm(len(x), generator=gen)
        total = 0.0
        for k in range(0, len(x), batch_size):
            if lr_final is not None:
                for group in opt.param_groups:
                    group["lr"] = lr + (lr_final - lr) * step / max(batches - 1, 1)
                step += 1
            idx = perm[k : k + batch_size]
            _, logp, ent = policy.evaluate_actions(x[idx], y[idx])
            nll = -(logp * wt[idx]).mean() if wt is not None else -logp.mean()
            loss = nll - ent_coef * (ent.mean() if ent is not None else 0.0)
            opt.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
            opt.step()
            total += float(loss.detach()) * len(idx)
        losses.append(total / len(x))
    policy.set_training_mode(False)
    return losses


class DAggerMixture(Policy):
    """The DAgger behaviour policy: each step the expert labels the team's observations; the
    team then does the expert's actions with probability ``beta`` (seeded by the episode seed),
    otherwise the learner's deterministic ones (with ``safe``, those filtered by
    :class:`~deform_policies.safety.SafetyFilter`, as ``safe:`` deploys the learner: the rounds
    then visit the states the filtered learner visits).  ``features`` and ``labels`` keep every
    step's ``(N, F)`` features and ``(N, 2)`` expert labels.

    Args:
        model: the learner (an SB3 PPO model on the feature map ``features``).
        expert: the labelling policy.
        beta: the probability of acting with the expert's actions.
        features: the learner's feature map (:data:`~deform_policies.features.FEATURE_MAPS`).
        safe: filter the learner's actions (not the expert's) through the default safety filter.
    """

    def __init__(self, model: PPO, expert: Any, beta: float, features: str = FEATURES, safe: bool = False) -> None:
        self.model, self.expert, self.beta, self.feature_name = model, expert, beta, features
        self.filter = SafetyFilter(None) if safe else None

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        self.spec = spec
        self.fmap = feature_map(self.feature_name, spec)
        self.expert.reset(spec, seed=seed)
        if self.filter is not None:
            self.filter.reset(spec, seed)
        self.rng = np.random.default_rng([0 if seed is None else int(seed), 0xDA])
        self.features: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        spec = self.spec
        agents = [a for a in spec.agents if a in observations]
        f = self.fmap(np.stack([observations[a] for a in agents]), [spec.agents.index(a) for a in agents])
        label = self.expert.act(observations)
        self.features.append(f)
        self.labels.append(np.stack([np.clip(label[a], -1, 1) for a in agents]))
        if self.rng.random() < self.beta:
            return label
        a, _ = self.model.predict(f, deterministic=True)
        learner = {ag: np.clip(a[i], -1, 1) for i, ag in enumerate(agents)}
        if self.filter is None:
            return learner
        return self.filter.filter_actions(observations, learner)


def dagger_rollout(model_path: str, scenario: str, seed: int, beta: float, expert: str = "deform", num_robots: int = 4, max_cycles: int | None = None,
                   features: str = FEATURES, safe: bool = False) -> dict[str, Any]:
    """One DAgger episode of :class:`DAggerMixture` (the learner ``model_path`` on the feature
    map ``features``, through the safety filter with ``safe``; the expert labelling).  Returns
    features, expert labels and the episode's outcome."""
    mix = DAggerMixture(PPO.load(model_path, device="cpu"), make_policy(expert), beta, features, safe)
    ep = rollout(_env(scenario, num_robots, max_cycles), mix, seed)
    return {"features": np.concatenate(mix.features), "actions": np.concatenate(mix.labels).astype(np.float32),
            "success": bool(ep.metrics.get("success")), "time": ep.metrics.get("time"), "collisions": float(ep.metrics.get("collisions") or 0.0)}


def beta_schedule(kind: str, beta0: float, round_: int, rounds: int) -> float:
    """The probability that the expert acts in DAgger round ``round_`` (1-based) of ``rounds``.

    ``"exponential"``: ``beta0 ** round_`` (Ross et al.'s suggestion); ``"linear"``: from
    ``beta0`` down to 0 in the last round; ``"constant"``: ``beta0``; ``"none"``: 0 (the learner
    always drives).
    """
    if kind == "exponential":
        return float(beta0**round_)
    if kind == "linear":
        return float(beta0 * (rounds - round_) / max(1, rounds - 1)) if rounds > 1 else 0.0
    if kind == "constant":
        return float(beta0)
    if kind == "none":
        return 0.0
    raise ValueError(f"beta schedule must be 'exponential', 'linear', 'constant' or 'none', got {kind!r}")


def dagger(
    model: PPO, demos: Demonstrations, scenarios: list[str], rounds: int = 3, episodes_per_round: int = 4, seed: int = 0, beta0: float = 0.5,
    epochs: int = 10, workers: int | None = None, max_cycles: int | None = None, log=print, schedule: str = "exponential",
    store: DemonstrationStore | None = None, expert: str = "deform", mapper: Mapper | None = None, weigh: Callable[[Demonstrations], np.ndarray] | None = None,
    first_epochs: int | None = None, checkpoint: Callable[[int, PPO], None] | None = None, lr_final: float | None = None, safe: bool = False,
) -> tuple[PPO, Demonstrations, list[dict]]:
    """DAgger rounds starting from ``model`` (usually behaviour-cloned on ``demos``).

    The learner sees the feature map of ``demos`` (``demos.feature_map``).  Round r (1-based)
    lets the learner drive with the expert acting with probability
    ``beta_schedule(schedule, beta0, r, rounds)``, on seeds :func:`~deform_train.seeds.dagger_seed`
    (disjoint from the demonstration seeds, which are below 900, and from the evaluation seeds
    900-999); the learner episodes run in ``workers`` processes (or through ``mapper``, as in
    :func:`collect_demonstrations`), each labelled by its own copy of the expert.  With ``store``, each round's labelled data is written there as it is made and
    a round already stored is not run again (the run resumes); the network is retrained on all
    the data after every round (a run of stored rounds is trained on once, after its last one).
    ``weigh(demos)``: the per-sample weights of the fit (:func:`proximity_weights`), or None.
    ``first_epochs``: the passes of this call's first fit (default ``epochs``; more for a
    model that has not been fitted yet).  ``checkpoint(r, model)`` is called after each fit.
    ``lr_final``: each fit's learning-rate decay (:func:`behaviour_clone`).  ``safe``: the
    learner drives through the safety filter (:class:`DAggerMixture`).
    Returns the model, the aggregated data and one summary per round.
    """
    history = []
    for r in range(1, rounds + 1):
        beta = beta_schedule(schedule, beta0, r, rounds)
        part = f"round_{r:03d}"
        if store is not None and store.has(part):
            new = store.get(part)
            outs = None
        else:
            with tempfile.TemporaryDirectory() as tmp:
                path = os.path.join(tmp, "learner.zip")
                model.save(path)
                jobs = [(path, scenarios[k % len(scenarios)], dagger_seed(seed, r, k), beta, expert, 4, max_cycles, demos.feature_map, safe)
                        for k in range(episodes_per_round)]
                outs = (mapper or parallel_map)(_dagger_job, jobs, workers)
            new = Demonstrations.concat([Demonstrations(features=o["features"], actions=o["actions"], episode=np.zeros(len(o["actions"]), int), feature_map=demos.feature_map)
                                         for o in outs])
            if store is not None:
                store.put(part, new)
        demos = Demonstrations.concat([demos, new])
        next_stored = store is not None and r < rounds and store.has(f"round_{r + 1:03d}")
        if next_stored:
            losses = [float("nan")]
        else:
            n_ep = first_epochs if first_epochs is not None else epochs
            first_epochs = None
            losses = behaviour_clone(model, demos, epochs=n_ep, seed=seed + r, weights=weigh(demos) if weigh else None, lr_final=lr_final)
            if checkpoint is not None:
                checkpoint(r, model)
        success = float(np.mean([o["success"] for o in outs])) if outs else float("nan")
        summary = {"round": r, "beta": beta, "samples": demos.samples, "learner_success": success, "loss": losses[-1], "reused": outs is None}
        if outs:
            summary["learner_collisions"] = float(np.mean([o["collisions"] for o in outs]))
        history.append(summary)
        log(f"dagger round {r}: beta {beta:.3f}, {summary['samples']} samples, learner success in its rollouts {success:.2f}"
            + (f", collisions {summary['learner_collisions']:.2f}" if outs else "") + f", loss {summary['loss']:.3f}"
            + (" (data reused from the store)" if outs is None else ""))
    return model, demos, history


def _dagger_job(args):
    return dagger_rollout(*args)


def _expert_data(scenarios: list[str], episodes: int, seed: int, workers: int | None, max_cycles: int | None, mapper: Mapper | None = None,
                 features: str = FEATURES) -> Demonstrations:
    """``episodes`` expert episodes, seeds ``seed .. seed + episodes - 1`` dealt round-robin
    over ``scenarios`` (with two scenarios: even seeds on the first, odd on the second)."""
    return Demonstrations.concat(collect_demonstrations([sc], range(seed + k, seed + episodes, len(scenarios)), workers=workers, max_cycles=max_cycles, mapper=mapper,
                                                        features=features)
                                 for k, sc in enumerate(scenarios))


def _model_for(scenario: str, num_robots: int, seed: int, settings: PPOSettings, net: str = "mlp") -> PPO:
    """A fresh learner: PPO (``settings``) with the network ``net`` (:mod:`deform_policies.encoders`)."""
    venv = PettingZooVecEnv({"scenario": scenario, "num_robots": num_robots}, copies=1, seed=seed)
    if net == "mlp":
        return build_ppo(venv, settings, seed)
    spec = venv.team_spec()
    s = settings
    kw = team_policy_kwargs(net, spec.num_robots, spec.layout.lidar_rays, spec.layout.depth_rays, s.net_arch, s.log_std_init)
    return PPO("MlpPolicy", venv, n_steps=s.n_steps, batch_size=s.batch_size, n_epochs=s.n_epochs, learning_rate=s.learning_rate, gamma=s.gamma,
               gae_lambda=s.gae_lambda, clip_range=s.clip_range, ent_coef=s.ent_coef, vf_coef=s.vf_coef, max_grad_norm=s.max_grad_norm,
               policy_kwargs=kw, seed=seed, device="cpu")


def _weigher(near_weight: float, scenario: str, num_robots: int) -> Callable[[Demonstrations], np.ndarray] | None:
    if not near_weight:
        return None
    env = _env(scenario, num_robots, None)
    env.reset(seed=0)
    spec = env.team_spec
    return lambda d: proximity_weights(spec, d["features"], factor=near_weight)


def train_bc(
    scenarios: list[str], episodes: int = 20, seed: int = 0, out: str | Path = "models/bc_corridor", epochs: int = 30, workers: int | None = None,
    settings: PPOSettings = PPOSettings(), max_cycles: int | None = None, log=print, mapper: Mapper | None = None, net: str = "mlp",
    near_weight: float = 0.0, lr_final: float | None = None, features: str = FEATURES,
) -> Path:
    """Collect ``episodes`` expert episodes (see :func:`_expert_data`; ``mapper`` as in
    :func:`collect_demonstrations`) and behaviour-clone the network ``net`` (``"mlp"`` or
    ``"deepsets"`` or ``"deepsets-conv"``, :mod:`deform_policies.encoders`), samples near a teammate or an obstacle
    weighted ``1 + near_weight`` (:func:`proximity_weights`), the learning rate decaying to
    ``lr_final`` if given (:func:`behaviour_clone`), on the feature map ``features``; writes
    ``OUT.zip`` (a PPO model) and ``OUT.json``."""
    out = Path(out).with_suffix("")
    out.parent.mkdir(parents=True, exist_ok=True)
    set_random_seed(seed)
    t0 = time.perf_counter()
    demos = _expert_data(scenarios, episodes, seed, workers, max_cycles, mapper, features)
    t_collect = time.perf_counter() - t0
    model = _model_for(scenarios[0], 4, seed, settings, net)
    weigh = _weigher(near_weight, scenarios[0], 4)
    losses = behaviour_clone(model, demos, epochs=epochs, seed=seed, weights=weigh(demos) if weigh else None, lr_final=lr_final)
    wall = time.perf_counter() - t0
    log(f"bc: {demos.samples} samples from {episodes} expert episodes ({t_collect:.0f} s), {epochs} epochs, final loss {losses[-1]:.3f}, action MSE {action_error(model, demos):.4f}")
    path = out.with_suffix(".zip")
    model.save(path)
    write_sidecar(out, {"algo": "BC", "features": features, "net": net, "near_weight": near_weight, "scenarios": scenarios, "num_robots": 4, "seed": seed, "expert_episodes": episodes,
                        "samples": demos.samples, "epochs": epochs, "lr_final": lr_final, "wall_s": round(wall, 1), "collect_s": round(t_collect, 1), "losses": losses, "command": " ".join(sys.argv)})
    return path


def train_dagger(
    scenarios: list[str], rounds: int = 3, episodes_per_round: int = 4, seed: int = 0, out: str | Path = "models/dagger_corridor", init_from: str | None = None,
    bc_episodes: int = 8, epochs: int = 10, workers: int | None = None, max_cycles: int | None = None, log=print,
    schedule: str = "exponential", beta0: float = 0.5, data: str | Path | None = None, mapper: Mapper | None = None,
    net: str = "mlp", near_weight: float = 0.0, bc_epochs: int = 30, lr_final: float | None = None, features: str | None = None,
    safe: bool = False,
) -> Path:
    """DAgger from a BC model (``init_from``, or a fresh BC on ``bc_episodes`` expert episodes).

    ``data``: the directory of the aggregated data set (:class:`DemonstrationStore`; default
    ``OUT_data/``): the expert demonstrations and each round's labels are written there as they
    are made, and found there again when the same command runs a second time, so an interrupted
    run resumes and no episode is collected twice.  ``net``, ``near_weight``: as in
    :func:`train_bc` (``net`` only for a fresh model, fitted ``bc_epochs`` passes; with
    ``init_from`` the network is that model's); ``lr_final``: every fit's learning-rate decay
    (:func:`behaviour_clone`).  The model after each round's fit is kept as
    ``OUT_rounds/round_NNN.zip``.  ``features``: the feature map (default: ``init_from``'s, as
    its sidecar names it, else :data:`~deform_policies.features.FEATURES`).  ``safe``: the
    learner drives its rounds through the safety filter (:class:`DAggerMixture`).
    """
    out = Path(out).with_suffix("")
    out.parent.mkdir(parents=True, exist_ok=True)
    set_random_seed(seed)
    t0 = time.perf_counter()
    features = resolve_features(features, init_from)
    store = DemonstrationStore(data if data is not None else out.parent / f"{out.name}_data", features)
    if store.has("bc"):
        demos = store.get("bc")
        log(f"dagger: {demos.samples} demonstration samples reused from {store.path('bc')}")
    else:
        demos = _expert_data(scenarios, bc_episodes, seed, workers, max_cycles, mapper, features)
        store.put("bc", demos)
    weigh = _weigher(near_weight, scenarios[0], 4)
    first = None
    if init_from:
        model = PPO.load(init_from, device="cpu")
    else:
        model = _model_for(scenarios[0], 4, seed, PPOSettings(), net)
        if store.has("round_001"):  # the rounds are stored: the first fit is on them, from scratch
            first = bc_epochs
        else:
            behaviour_clone(model, demos, epochs=bc_epochs, seed=seed, weights=weigh(demos) if weigh else None, lr_final=lr_final)
    model, demos, history = dagger(model, demos, scenarios, rounds, episodes_per_round, seed, beta0=beta0, epochs=epochs, workers=workers,
                                   max_cycles=max_cycles, log=log, schedule=schedule, store=store, mapper=mapper, weigh=weigh, first_epochs=first, lr_final=lr_final, safe=safe,
                                   checkpoint=lambda r, m: m.save(out.parent / f"{out.name}_rounds" / f"round_{r:03d}.zip"))
    wall = time.perf_counter() - t0
    path = out.with_suffix(".zip")
    model.save(path)
    write_sidecar(out, {"algo": "DAgger", "features": features, "net": net if not init_from else None, "near_weight": near_weight,
                        "scenarios": scenarios, "num_robots": 4, "seed": seed, "rounds": history, "bc_episodes": bc_episodes,
                        "schedule": schedule, "beta0": beta0, "lr_final": lr_final, "safe_rounds": safe, "data": str(store.directory), "samples": demos.samples, "init_from": init_from,
                        "wall_s": round(wall, 1), "command": " ".join(sys.argv)})
    return path

