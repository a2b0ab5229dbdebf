"""The one mapping between a robot's normalised action and its unicycle command.

==========  ===================================  ==================================
index       action ``a`` in ``[-1, 1]``          command
==========  ===================================  ==================================
0           speed                                ``v = (a + 1) / 2 * v_max`` in [0, v_max], m/s
1           turn                                 ``w = a * w_max`` in [-w_max, w_max], rad/s
==========  ===================================  ==================================

The env drives its robots with :func:`action_to_command`; controllers that think in
(v, w) convert with :func:`command_to_action` (also ``TeamSpec.action_from_command``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["action_to_command", "command_to_action"]


def action_to_command(action: np.ndarray, v_max: float, w_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Unicycle commands ``(v, w)`` (m/s, rad/s) for normalised actions ``(..., 2)``, clipped to [-1, 1] first."""
    a = np.clip(np.asarray(action, float), -1.0, 1.0)
    return 0.5 * (a[..., 0] + 1.0) * v_max, a[..., 1] * w_max


def command_to_action(v: np.ndarray | float, w: np.ndarray | float, v_max: float, w_max: float) -> np.ndarray:
    """Normalised float32 action(s) ``(..., 2)`` for unicycle commands, clipped to the limits first."""
    v = np.clip(np.asarray(v, float), 0.0, v_max)
    w = np.clip(np.asarray(w, float), -w_max, w_max)
    return np.stack([2.0 * v / v_max - 1.0, w / w_max], axis=-1).astype(np.float32)
