"""Slot quality you can see and score: trained checkpoints run on held-out simulator episodes.

`slotwm-quality savi` scores SAVi's slot segmentations against the simulator's (FG-ARI, mBO) and its reconstructions;
`slotwm-quality world-model` decodes the world model's imagined futures and compares them with the real ones (PSNR,
SSIM, slot MSE per rollout step). Both write metrics.json, a PNG grid and an animated GIF. See cli.py.
"""
