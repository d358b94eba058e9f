"""LieGrasPFormer: one-stage 6-DoF grasp regression in the se(3) Lie algebra with a Gaussian grasp quality."""
