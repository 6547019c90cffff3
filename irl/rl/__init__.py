"""RL interface: learned rewards inside Gymnasium / stable-baselines3 environments."""
