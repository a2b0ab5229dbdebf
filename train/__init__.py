"""stable-baselines3 training against the DEFORM expert (PPO with parameter sharing, imitation);
added by the training issue."""
