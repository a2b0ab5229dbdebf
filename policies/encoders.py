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

Acting (no torch): :class:`NumpyActor` computes a trained policy's mean action in numpy, and
:class:`StackedActors` several fits of one network at once, each layer one stacked product for
all members (an ensemble, :class:`~deform_policies.learned.EnsemblePolicy`); a single actor is a
stack of one, so a member acts in an ensemble exactly as alone.  Their convolutions lay the rays
out position by position (``(L, C)``, where torch has ``(C, L)``), and the ray layer's weights
are reordered to match, so the result is torch's to float32 rounding.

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

__all__ = ["RayConv", "TeamEncoder", "team_policy_kwargs", "NETWORKS", "NumpyActor", "StackedActors"]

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
    """``[(window index (L, k), W (k C, O), b (O,), pool)]`` of a :class:`RayConv` on ``rays``
    rays, for inputs laid out position by position (``(L, C)``): W's rows are k-major, then c."""
    out = []
    length = rays
    for layer, pool in ((conv.conv1, conv.pools[0]), (conv.conv2, conv.pools[1])):
        w = layer.weight.detach().numpy().astype(np.float32)  # (O, C, k)
        o, c, k = w.shape
        idx = np.arange(length)[:, None] + np.arange(k)[None, :] - k // 2  # torch's cross-correlation, same padding
        idx = idx % length if conv.circular else np.clip(idx, 0, length - 1)
        out.append((idx, np.ascontiguousarray(w.transpose(2, 1, 0).reshape(k * c, o)), layer.bias.detach().numpy().astype(np.float32).copy(), pool))
        length //= pool
    return out


def _code_order(convs: list[RayConv]) -> np.ndarray:
    """Where each of torch's ray codes (each sensor's ``(O, L')`` flattened channel-major, one
    sensor after the other) sits in the position-major codes ``(L', O)`` this module computes."""
    order, start = [], 0
    for conv in convs:
        o = conv.conv2.out_channels
        q = np.arange(conv.out_len)
        order.append(start + (q[:, None] + conv.out_len * np.arange(o)[None, :]).ravel())  # ours (q, o) <- torch's o L' + q
        start += o * conv.out_len
    return np.concatenate(order)


def _layers_from(layers: list[tuple[np.ndarray, np.ndarray, str]], rows: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """``layers`` with the first layer's input rows reordered: input ``k`` is torch's ``rows[k]``."""
    (w, b, act), rest = layers[0], layers[1:]
    return [(np.ascontiguousarray(w[rows]), b, act), *rest]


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
            convs = [c for c in (ext.lidar_conv, ext.depth_conv) if c is not None]
            ray_net = _layers(ext.ray_net) if ext.ray_net is not None else None
            if ray_net is not None and ext.ray_mode == "conv":
                ray_net = _layers_from(ray_net, _code_order(convs))
            self.team = {"n": ext.n, "mates": ext.mates, "goal": ext.goal, "rays": ext.ray_slice, "index": ext.index,
                         "ids": ext.mate_ids.numpy().astype(np.float32), "phi": _layers(ext.phi),
                         "ray_net": ray_net, "lidar": ext.lidar_rays, "conv": ext.ray_mode == "conv",
                         "lidar_conv": _conv_layers(ext.lidar_conv, ext.lidar_rays) if ext.lidar_conv is not None else None,
                         "depth_conv": _conv_layers(ext.depth_conv, ext.rays - ext.lidar_rays) if ext.depth_conv is not None else None}
        elif not isinstance(ext, FlattenExtractor):
            raise TypeError(f"NumpyActor: cannot run the features extractor {type(ext).__name__}")
        self.head = _layers(policy.mlp_extractor.policy_net) + _layers(policy.action_net)
        self._net = StackedActors([self])  # the one implementation: a stack of one member

    def features(self, x: np.ndarray) -> np.ndarray:
        """The extractor's output ``(B, features_dim)`` for features ``(B, F)`` (the ray codes
        position-major, see :func:`_code_order`)."""
        return self._net.features(np.asarray(x, np.float32))[0]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Mean actions ``(B, 2)`` float32 (not clipped) for features ``(B, F)``."""
        return self._net(x)[0]


def _stack_layers(per_member: list[list[tuple]], what: str) -> list[tuple]:
    """Dense layers of M members, stacked: ``[(W (M, in, out), b (M, 1, out), activation)]``."""
    first = per_member[0]
    for m, layers in enumerate(per_member[1:], start=1):
        if [(w.shape, act) for w, _, act in layers] != [(w.shape, act) for w, _, act in first]:
            raise ValueError(f"StackedActors: member {m}'s {what} layers differ from member 0's")
    return [(np.stack([ls[i][0] for ls in per_member]), np.stack([ls[i][1] for ls in per_member])[:, None], first[i][2])
            for i in range(len(first))]


def _stack_conv(per_member: list[list[tuple]], what: str) -> list[tuple]:
    """Convolutions of M members (:func:`_conv_layers` each), stacked:
    ``[(window index (L, k), W (M, 1, k C, O), b (M, 1, 1, O), pool)]``."""
    first = per_member[0]
    for m, layers in enumerate(per_member[1:], start=1):
        if [(idx.tobytes(), w.shape, pool) for idx, w, _, pool in layers] != [(idx.tobytes(), w.shape, pool) for idx, w, _, pool in first]:
            raise ValueError(f"StackedActors: member {m}'s {what} differs from member 0's")
    return [(first[i][0], np.stack([ls[i][1] for ls in per_member])[:, None], np.stack([ls[i][2] for ls in per_member])[:, None, None], first[i][3])
            for i in range(len(first))]


def _run_stacked(layers: list[tuple], x: np.ndarray) -> np.ndarray:
    """Stacked dense layers: ``x`` ``(B, in)`` (the same rows for every member) or ``(M, B, in)``
    -> ``(M, B, out)``."""
    for w, b, act in layers:
        x = x @ w + b
        if act == "relu":
            np.maximum(x, 0.0, out=x)
        elif act == "tanh":
            np.tanh(x, out=x)
    return x


class StackedActors:
    """Several :class:`NumpyActor` of the same architecture run as one: each layer of all M
    members is one stacked matrix product, so the numpy calls per step do not grow with M.

    Each member's output is its own :class:`NumpyActor`'s output, bit for bit (the same
    products, one per member and robot; a :class:`NumpyActor` is a stack of one, and a test
    compares them).  An ensemble of fits of one network
    (:class:`~deform_policies.learned.EnsemblePolicy`) uses this.

    Args:
        actors: the members (at least one), all with the same layer shapes and extractor.

    Raises:
        ValueError: no member, or members whose layers or extractors differ.

    Call: features ``(B, F)`` -> mean actions ``(M, B, 2)`` float32 (not clipped), member by member.
    """

    def __init__(self, actors: list[NumpyActor]) -> None:
        actors = list(actors)
        if not actors:
            raise ValueError("StackedActors: needs at least one actor")
        teams = [a.team for a in actors]
        for m, t in enumerate(teams):
            if (t is None) != (teams[0] is None):
                raise ValueError(f"StackedActors: member {m} has {'a flat extractor' if t is None else 'a TeamEncoder'}, member 0 has not")
        self.size = len(actors)
        self.team: dict[str, Any] | None = None
        t0 = teams[0]
        if t0 is not None:
            for m, t in enumerate(teams[1:], start=1):
                same = (t["n"], t["mates"], t["goal"], t["rays"], t["index"], t["lidar"], t["conv"], t["ray_net"] is None,
                        t["lidar_conv"] is None, t["depth_conv"] is None)
                if same != (t0["n"], t0["mates"], t0["goal"], t0["rays"], t0["index"], t0["lidar"], t0["conv"], t0["ray_net"] is None,
                            t0["lidar_conv"] is None, t0["depth_conv"] is None):
                    raise ValueError(f"StackedActors: member {m}'s TeamEncoder differs from member 0's")
            self.team = dict(t0)
            self.team["phi"] = _stack_layers([t["phi"] for t in teams], "phi")
            if t0["ray_net"] is not None:
                self.team["ray_net"] = _stack_layers([t["ray_net"] for t in teams], "ray network")
            for k in ("lidar_conv", "depth_conv"):
                if t0[k] is not None:
                    self.team[k] = _stack_conv([t[k] for t in teams], k)
        self.head = _stack_layers([a.head for a in actors], "head")

    @staticmethod
    def _conv(layers: list[tuple], x: np.ndarray) -> np.ndarray:
        """:meth:`RayConv.forward` of all members: ``x`` ``(B, L, 2)`` (the scaled ranges and
        ``exp(-10 r)``, position by position) -> codes ``(M, B, L' O)``, position-major.

        Each layer gathers every position's window (``(.., L, k C)``), multiplies it by the
        member's ``(k C, O)`` weights, max-pools along the positions, then adds the bias and
        applies the ReLU: on the pooled values, fewer, and the same as pooling ``relu(y + b)``
        (adding one number to every value of a pool, and rounding, keeps their order)."""
        x = x[None]  # (1, B, L, C): the same input for every member
        for idx, w, b, pool in layers:
            m, bsz, length = x.shape[0], x.shape[1], x.shape[2]
            win = np.take(x, idx, axis=2).reshape(m, bsz, length, -1)  # (m, B, L, k C): k-major, then c
            y = win @ w  # (M, B, L, O)
            keep = (length // pool) * pool
            x = y[:, :, 0:keep:pool]
            for j in range(1, pool):
                np.maximum(x, y[:, :, j:keep:pool], out=x)
            x = x + b
            np.maximum(x, 0.0, out=x)
        return x.reshape(x.shape[0], x.shape[1], -1)

    def features(self, x: np.ndarray) -> np.ndarray:
        """The members' extractor outputs ``(M, B, features_dim)`` for features ``(B, F)``."""
        t, k = self.team, self.size
        if t is None:
            return np.broadcast_to(x, (k, *x.shape))
        b, n = len(x), t["n"]
        own = x[:, t["index"]]
        mates = x[:, t["mates"]].reshape(b, n - 1, 5)
        dist = np.sqrt(mates[..., 0] ** 2 + mates[..., 1] ** 2 + np.float32(1e-12))[..., None]
        ids = t["ids"][np.argmax(own, axis=1)]
        h = np.concatenate([mates, dist, ids], axis=-1)[None]  # (1, B, N-1, 6 + N): the same rows for every member
        for w, bias, act in t["phi"]:  # one (N-1, in) product per member and robot, as NumpyActor's
            h = h @ w[:, None] + bias[:, None]  # (M, B, N-1, mate_dim)
            if act == "relu":
                np.maximum(h, 0.0, out=h)
            elif act == "tanh":
                np.tanh(h, out=h)
        shared = np.concatenate([x[:, 0:2], x[:, t["goal"]], own], axis=1)
        parts = [np.broadcast_to(shared, (k, *shared.shape)), h.sum(axis=2), h.max(axis=2)]
        if t["ray_net"] is not None:
            r = x[:, t["rays"]]
            if t["conv"]:
                both = np.stack([r, np.exp(np.float32(-10.0) * r)], axis=-1)  # (B, L + D, 2)
                codes = []
                if t["lidar_conv"] is not None:
                    codes.append(self._conv(t["lidar_conv"], both[:, : t["lidar"]]))
                if t["depth_conv"] is not None:
                    codes.append(self._conv(t["depth_conv"], both[:, t["lidar"] :]))
                parts.append(_run_stacked(t["ray_net"], np.concatenate(codes, axis=2)))
            else:
                parts.append(_run_stacked(t["ray_net"], r))
        return np.concatenate(parts, axis=2)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Mean actions ``(M, B, 2)`` float32 (not clipped) of each member for features ``(B, F)``."""
        x = np.asarray(x, np.float32)
        return _run_stacked(self.head, self.features(x)).astype(np.float32)
