"""Split-latent hierarchical diffusion grasp model (after "Fixed Reality, Diffused Possibility"), CPU-scaled.

Modules: :mod:`.encoder` (fixed latent, multi-view MAE pre-training), :mod:`.gcd` (global conditional
diffusion), :mod:`.lcd` (local conditional diffusion), :mod:`.harmonic` (harmonic grasp field),
:mod:`.vae` (grasp VAE), :mod:`.model` (the whole model + ablation switches), :mod:`.proposer`
(the :class:`DiffusionProposer`), :mod:`.checkpoint`, :mod:`.data_gen` (physics-labelled data),
:mod:`.train` (training command).
"""
