"""The grasp evaluator: a small point network that scores one grasp from the cloud around its hand,
trained on physics labels of our own proposers' samples ("on-generator", as GraspGen's discriminator)."""
