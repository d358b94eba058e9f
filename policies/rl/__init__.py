"""RL on grasp proposals as action primitives: grounded observations, a set-structured actor-critic, PPO training."""
