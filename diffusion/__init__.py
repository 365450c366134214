"""The diffusion policy of the paper (latent MLP + denoiser MLP, DDPM) and the BC baseline: config,
schedule, networks, samplers, the compiled fast path, training and checkpoints."""
