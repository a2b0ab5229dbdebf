"""A policy whose process dies mid-episode (for the backends' lost-worker tests)."""

import os


class DyingPolicy:
    def reset(self, spec, seed=None):
        self.n = 0

    def act(self, observations):
        self.n += 1
        if self.n > 3:
            os._exit(13)  # as a kill or the out-of-memory killer would: no exception, no result
        return {a: [0.0, 0.0] for a in observations}
