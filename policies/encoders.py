"""The learner's network: a permutation-invariant team encoder as an SB3 features extractor.

:func:`~deform_policies.features.ego_features` gives each robot one flat vector (layout in
that module).  A plain MLP on it has to learn the same "where is a teammate, how close is it"
function three times over, once per teammate slot, and ties each teammate to a fixed input
position.  :class:`TeamEncoder` instead reads the vector in its blocks:

* **teammates** (DeepSets, Zaheer et al. 2017): each teammate's row — its position in the
  robot's frame (/3 m), cos/sin of the relative heading, its speed (/v_max), its distance
  (/3 m, computed here) and a one-hot of *which* robot it is (recovered from the robot's own
  index: the block lists the other robots in index order) — goes through one shared MLP
  ``phi``; the team is the sum and the max over teammates of ``phi``.  The result does not
  depend on the order of the teammates in the block, and what is learned about one teammate
  serves every other;
* **rays** (lidar and depth, ranges / range_max): an MLP (``--net deepsets``), or, with
  ``--net deepsets-conv``, a small 1-D convolution per sensor (:class:`RayConv`) followed by one
  linear layer.  A range profile is a picture: a gap, a wall's end or a teammate is the same
  shape wherever it lies in the ray fan, and a convolution learns it once for every bearing,
  where the MLP learns it per ray;
* **self** (velocity, look-ahead point, goal direction and distance, own index): passed through.

The concatenation ``[self, sum phi, max phi, rays]`` is the features vector on which SB3's
policy and value heads (``net_arch``) act, so behaviour cloning, DAgger and PPO fine-tuning
train the same network (a BC model's ``.zip`` is a PPO model: ``deform train ppo --init-from``).
The input is exactly the features every learned policy sees; only the network differs.

Import cost: torch and stable-baselines3 are imported with this module, which only the
training code and :class:`~deform_policies.learned.SB3Policy` (through ``PPO.load``) need.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

__all__ = ["RayConv", "TeamEncoder", "team_policy_kwargs", "NETWORKS", "NumpyActor"]

#: the learner networks ``deform train bc|dagger --net`` knows
NETWORKS = ("mlp", "deepsets", "deepsets-conv")


class RayConv(nn.Module):
    """Two 1-D convolutions over one sensor's ranges, each followed by ReLU and a max-pool.

    The input has two channels per ray: the scaled range ``r`` (range / range_max, in [0, 1])
    and ``exp(-10 r)``, which is large only for near returns (within about a tenth of the
    range), so that the first layer sees a close wall as sharply as a far gap.  The lidar is a
    full circle, so its convolutions wrap around (``circular=True``); the depth camera's fan has
    two ends, which are extended by their edge values (``replicate``).

    Args:
        rays: R, the number of rays (> 0).
        circular: wrap the padding around (a 360-degree lidar).
        filters: channels of both convolutions.
        kernel: the (odd) kernel width, in rays.
        pools: the max-pool widths after the first and the second convolution (floor mode: a
            tail shorter than the width is dropped).

    Input ``(B, R)`` float32, output ``(B, filters * out_len)`` with
    ``out_len = (R // pools[0]) // pools[1]``.
    """

    def __init__(self, rays: int, circular: bool, filters: int = 16, kernel: int = 5, pools: tuple[int, int] = (3, 4)) -> None:
        super().__init__()
        if rays <= 0 or kernel % 2 == 0:
            raise ValueError(f"RayConv: needs rays > 0 and an odd kernel, got rays={rays}, kernel={kernel}")
        self.out_len = (int(rays) // pools[0]) // pools[1]
        if self.out_len < 1:
            raise ValueError(f"RayConv: {rays} rays pooled by {pools[0]} then {pools[1]} leave nothing")
        self.circular = bool(circular)
        mode = "circular" if circular else "replicate"
        self.conv1 = nn.Conv1d(2, filters, kernel, padding=kernel // 2, padding_mode=mode)
        self.conv2 = nn.Conv1d(filters, filters, kernel, padding=kernel // 2, padding_mode=mode)
        self.pools = (int(pools[0]), int(pools[1]))
        self.out_dim = filters * self.out_len

    def forward(self, r: th.Tensor) -> th.Tensor:
        """Scaled ranges ``(B, R)`` -> codes ``(B, out_dim)``."""
        x = th.stack([r, th.exp(-10.0 * r)], dim=1)
        x = nn.functional.max_pool1d(th.relu(self.conv1(x)), self.pools[0])
        x = nn.functional.max_pool1d(th.relu(self.conv2(x)), self.pools[1])
        return x.flatten(1)


class TeamEncoder(BaseFeaturesExtractor):
    """DeepSets over teammates, an MLP or convolutions over the rays (see the module docstring).

    Args:
        observation_space: the ``(F,)`` Box of :func:`~deform_policies.features.ego_features`.
        num_robots: N (the teammates block has ``5 (N - 1)`` values, the index block N).
        lidar_rays: L; depth_rays: D.
        mate_dim: width of ``phi``'s layers and of each pooled vector.
        ray_dim: width of the ray MLP's layers (``rays="mlp"``) or of the linear layer after
            the convolutions (``rays="conv"``).
        rays: ``"mlp"`` (``--net deepsets``) or ``"conv"`` (``--net deepsets-conv``: a
            :class:`RayConv` for the lidar and one for the depth camera).

    Raises:
        ValueError: ``F`` is not the ego-v1 size for (N, L, D), or ``rays`` is unknown.

    Input ``(B, F)`` float32, output ``(B, 11 + 2 mate_dim + ray_dim)`` (for N = 4: 11 self values).
    """

    def __init__(self, observation_space: gym.spaces.Box, num_robots: int, lidar_rays: int, depth_rays: int,
                 mate_dim: int = 64, ray_dim: int = 64, rays: str = "mlp") -> None:
        n, f = int(num_robots), int(observation_space.shape[0])
        if rays not in ("mlp", "conv"):
            raise ValueError(f"TeamEncoder: rays must be 'mlp' or 'conv', got {rays!r}")
        want = 2 + 5 * (n - 1) + 2 + 3 + lidar_rays + depth_rays + n
        if f != want:
            raise ValueError(f"TeamEncoder: {f} features, the ego-v1 layout for {n} robots, {lidar_rays} lidar and {depth_rays} depth rays has {want}")
        self_dim = 2 + 2 + 3 + n
        super().__init__(observation_space, features_dim=self_dim + 2 * mate_dim + ray_dim)
        self.n, self.rays = n, lidar_rays + depth_rays
        self.mates = slice(2, 2 + 5 * (n - 1))
        self.goal = slice(self.mates.stop, self.mates.stop + 5)
        self.ray_slice = slice(self.goal.stop, self.goal.stop + self.rays)
        self.index = slice(self.ray_slice.stop, f)
        # others[i] = the robots in robot i's teammates block, in block order
        others = th.tensor([[j for j in range(n) if j != i] for i in range(n)], dtype=th.long)
        self.register_buffer("mate_ids", nn.functional.one_hot(others, n).float(), persistent=False)  # (N, N-1, N)
        self.phi = nn.Sequential(nn.Linear(5 + 1 + n, mate_dim), nn.ReLU(), nn.Linear(mate_dim, mate_dim), nn.ReLU())
        self.lidar_rays, self.ray_mode = int(lidar_rays), rays
        self.lidar_conv = self.depth_conv = None
        if rays == "conv" and self.rays:
            self.lidar_conv = RayConv(lidar_rays, circular=True) if lidar_rays else None
            self.depth_conv = RayConv(depth_rays, circular=False) if depth_rays else None
            width = sum(c.out_dim for c in (self.lidar_conv, self.depth_conv) if c is not None)
            self.ray_net = nn.Sequential(nn.Linear(width, ray_dim), nn.ReLU())
        elif self.rays:
            self.ray_net = nn.Sequential(nn.Linear(self.rays, 2 * ray_dim), nn.ReLU(), nn.Linear(2 * ray_dim, ray_dim), nn.ReLU())
        else:
            self.ray_net = None

    def team(self, mates: th.Tensor, ids: th.Tensor) -> th.Tensor:
        """The teammates' set code ``(B, 2 mate_dim)``: ``[sum_j phi(m_j, id_j), max_j phi(m_j, id_j)]``.

        Args:
            mates: ``(B, N-1, 6)`` per-teammate rows (the 5 ego-v1 values and the distance / 3 m).
            ids: ``(B, N-1, N)`` one-hot of which robot each row is.
        """
        h = self.phi(th.cat([mates, ids], dim=-1))  # (B, N-1, mate_dim)
        return th.cat([h.sum(dim=1), h.max(dim=1).values], dim=1)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """Features ``(B, F)`` -> codes ``(B, features_dim)``."""
        b, n = x.shape[0], self.n
        own = x[:, self.index]  # (B, N) one-hot
        mates = x[:, self.mates].reshape(b, n - 1, 5)
        dist = th.sqrt(mates[..., 0] ** 2 + mates[..., 1] ** 2 + 1e-12).unsqueeze(-1)
        ids = th.einsum("bi,ijk->bjk", own, self.mate_ids)  # (B, N-1, N): which robot each teammate is
        parts = [x[:, 0:2], x[:, self.goal], own, self.team(th.cat([mates, dist], dim=-1), ids)]
        if self.ray_net is not None:
            parts.append(self.ray_net(self.ray_codes(x[:, self.ray_slice])))
        return th.cat(parts, dim=1)

    def ray_codes(self, r: th.Tensor) -> th.Tensor:
        """The ray MLP's input: the ranges ``(B, L + D)`` themselves, or the convolutions' codes."""
        if self.ray_mode == "mlp":
            return r
        codes = []
        if self.lidar_conv is not None:
            codes.append(self.lidar_conv(r[:, : self.lidar_rays]))
        if self.depth_conv is not None:
            codes.append(self.depth_conv(r[:, self.lidar_rays :]))
        return th.cat(codes, dim=1)


def team_policy_kwargs(net: str, num_robots: int, lidar_rays: int, depth_rays: int, net_arch: tuple[int, ...] = (128, 128),
                       log_std_init: float = -0.5) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` for the learner network ``net`` (``"mlp"``: SB3's flat MLP on the
    features; ``"deepsets"``: :class:`TeamEncoder` under the same ``net_arch`` heads;
    ``"deepsets-conv"``: the same with :class:`RayConv` on the rays)."""
    kw: dict[str, Any] = {"net_arch": {"pi": list(net_arch), "vf": list(net_arch)}, "log_std_init": log_std_init}
    if net == "mlp":
        return kw
    if net in ("deepsets", "deepsets-conv"):
        kw["features_extractor_class"] = TeamEncoder
        kw["features_extractor_kwargs"] = {"num_robots": int(num_robots), "lidar_rays": int(lidar_rays), "depth_rays": int(depth_rays)}
        if net == "deepsets-conv":
            kw["features_extractor_kwargs"]["rays"] = "conv"
        return kw
    raise ValueError(f"learner network must be one of {', '.join(NETWORKS)}, got {net!r}")


def _layers(seq: nn.Module) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """``[(W (out, in), b (out,), activation)]`` of a Sequential of Linear / ReLU / Tanh layers."""
    out: list[tuple[np.ndarray, np.ndarray, str]] = []
    for m in seq.children() if isinstance(seq, nn.Sequential) else [seq]:
        if isinstance(m, nn.Linear):
            out.append((m.weight.detach().numpy().astype(np.float32).T.copy(), m.bias.detach().numpy().astype(np.float32).copy(), "linear"))
        elif isinstance(m, (nn.ReLU, nn.Tanh)) and out:
            w, b, _ = out[-1]
            out[-1] = (w, b, "relu" if isinstance(m, nn.ReLU) else "tanh")
        else:
            raise TypeError(f"NumpyActor: cannot run layer {type(m).__name__}")
    return out


def _conv_layers(conv: RayConv, rays: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
    """``[(window index (L, k), W (C k, O), b (O,), pool)]`` of a :class:`RayConv` on ``rays`` rays."""
    out = []
    length = rays
    for layer, pool in ((conv.conv1, conv.pools[0]), (conv.conv2, conv.pools[1])):
        w = layer.weight.detach().numpy().astype(np.float32)  # (O, C, k)
        o, c, k = w.shape
        idx = np.arange(length)[:, None] + np.arange(k)[None, :] - k // 2  # torch's cross-correlation, same padding
        idx = idx % length if conv.circular else np.clip(idx, 0, length - 1)
        out.append((idx, w.reshape(o, c * k).T.copy(), layer.bias.detach().numpy().astype(np.float32).copy(), pool))
        length //= pool
    return out


def _run_conv(layers: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]], r: np.ndarray) -> np.ndarray:
    """:meth:`RayConv.forward` in numpy: ``(B, R)`` -> ``(B, out_dim)`` (channel-major, as torch flattens)."""
    x = np.stack([r, np.exp(np.float32(-10.0) * r)], axis=1)  # (B, C, L)
    for idx, w, b, pool in layers:
        bsz, c, length = x.shape
        win = x[:, :, idx].transpose(0, 2, 1, 3).reshape(bsz, length, -1)  # (B, L, C k), c-major then k
        y = win @ w + b  # (B, L, O)
        np.maximum(y, 0.0, out=y)
        keep = (length // pool) * pool
        x = y[:, :keep].reshape(bsz, length // pool, pool, -1).max(axis=2).transpose(0, 2, 1)  # (B, O, L // pool)
    return np.ascontiguousarray(x).reshape(len(x), -1)


def _run(layers: list[tuple[np.ndarray, np.ndarray, str]], x: np.ndarray) -> np.ndarray:
    for w, b, act in layers:
        x = x @ w + b
        if act == "relu":
            np.maximum(x, 0.0, out=x)
        elif act == "tanh":
            np.tanh(x, out=x)
    return x


class NumpyActor:
    """The deterministic action (the Gaussian's mean) of an SB3 ``ActorCriticPolicy`` in float32
    numpy: the same layers as ``policy.predict(x, deterministic=True)`` (to float32 rounding),
    without torch's per-operation overhead, which dominates for a team of a few robots.

    Supports a flat features extractor or :class:`TeamEncoder` (either ray network), and
    Linear / ReLU / Tanh heads.

    Args:
        policy: the SB3 policy (``model.policy``).

    Raises:
        TypeError: a layer or an extractor it cannot run.
    """

    def __init__(self, policy: Any) -> None:
        from stable_baselines3.common.torch_layers import FlattenExtractor

        ext = policy.pi_features_extractor if hasattr(policy, "pi_features_extractor") else policy.features_extractor
        self.team: dict[str, Any] | None = None
        if isinstance(ext, TeamEncoder):
            self.team = {"n": ext.n, "mates": ext.mates, "goal": ext.goal, "rays": ext.ray_slice, "index": ext.index,
                         "ids": ext.mate_ids.numpy().astype(np.float32), "phi": _layers(ext.phi),
                         "ray_net": _layers(ext.ray_net) if ext.ray_net is not None else None,
                         "lidar": ext.lidar_rays, "conv": ext.ray_mode == "conv",
                         "lidar_conv": _conv_layers(ext.lidar_conv, ext.lidar_rays) if ext.lidar_conv is not None else None,
                         "depth_conv": _conv_layers(ext.depth_conv, ext.rays - ext.lidar_rays) if ext.depth_conv is not None else None}
        elif not isinstance(ext, FlattenExtractor):
            raise TypeError(f"NumpyActor: cannot run the features extractor {type(ext).__name__}")
        self.head = _layers(policy.mlp_extractor.policy_net) + _layers(policy.action_net)

    def features(self, x: np.ndarray) -> np.ndarray:
        """The extractor's output ``(B, features_dim)`` for features ``(B, F)``."""
        t = self.team
        if t is None:
            return x
        b, n = len(x), t["n"]
        own = x[:, t["index"]]
        mates = x[:, t["mates"]].reshape(b, n - 1, 5)
        dist = np.sqrt(mates[..., 0] ** 2 + mates[..., 1] ** 2 + np.float32(1e-12))[..., None]
        ids = t["ids"][np.argmax(own, axis=1)]
        h = _run(t["phi"], np.concatenate([mates, dist, ids], axis=-1))
        parts = [x[:, 0:2], x[:, t["goal"]], own, h.sum(axis=1), h.max(axis=1)]
        if t["ray_net"] is not None:
            r = x[:, t["rays"]]
            if t["conv"]:
                codes = []
                if t["lidar_conv"] is not None:
                    codes.append(_run_conv(t["lidar_conv"], r[:, : t["lidar"]]))
                if t["depth_conv"] is not None:
                    codes.append(_run_conv(t["depth_conv"], r[:, t["lidar"] :]))
                r = np.concatenate(codes, axis=1)
            parts.append(_run(t["ray_net"], r))
        return np.concatenate(parts, axis=1)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Mean actions ``(B, 2)`` float32 (not clipped) for features ``(B, F)``."""
        x = np.asarray(x, np.float32)
        return _run(self.head, self.features(x)).astype(np.float32)
