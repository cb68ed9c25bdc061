"""The store of trained runs: a workdir's config, Orbax checkpoints and the variables they hold."""
