"""Handcrafted (training-free) place descriptors, evaluated through the same protocols as the
network: Scan Context (LiDAR) and tiny images (camera). The learned baselines are in
`lcpr_jax.models.baselines`."""
