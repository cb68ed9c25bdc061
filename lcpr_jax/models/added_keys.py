"""Model config keys added after runs were saved without them. A run's config.json or
checkpoint fingerprint without one of them trained the network its value here gives, so
building the network, recording an evaluation and resuming a run all read the same value."""

KEYS_ADDED_LATER = {
    "image_standardise": False,
    "point_turns": 1,
    "branch_weighting": "learned",
}


def model_value(model_config, key: str):
    """`model_config[key]`, or the value runs saved before `key` existed trained with."""
    return model_config.get(key, KEYS_ADDED_LATER[key])
