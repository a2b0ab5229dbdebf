"""Learning against the DEFORM expert (``deform_train``, from the ``train/`` folder).

* :mod:`.vec_env` — an SB3 ``VecEnv`` over env copies with one slot per robot (parameter sharing);
* :mod:`.ppo` — multi-agent PPO with one shared policy, checkpoints and a learning curve;
* :mod:`.imitation` — behaviour cloning and DAgger on the expert's demonstrations.

It builds on :mod:`deform_env` and :mod:`deform_policies` only.
"""
