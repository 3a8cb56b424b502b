"""The two diffusion models: training ``windows``, the conditional ``unet``, the DDPM/DDIM policy
(``diffusion``) and ``train``\\ ing with its checkpoints."""
