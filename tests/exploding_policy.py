"""A policy that fails mid-episode (for the evaluation harness tests)."""


class ExplodingPolicy:
    def reset(self, spec, seed=None):
        self.n = 0

    def act(self, observations):
        self.n += 1
        if self.n > 5:
            raise RuntimeError("boom")
        return {a: [0.0, 0.0] for a in observations}
