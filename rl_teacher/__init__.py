"""The reinforcement-learning teacher: PPO (rsl-rl-lib) in the batched MuJoCo env, its rewards, and
the trained actor as a controller of the observation/action contract."""
