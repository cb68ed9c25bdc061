"""From a data config to opened caches: generate the synthetic world if needed, read, prepare."""

from __future__ import annotations

import json
from pathlib import Path

from lcpr_jax.data.cache import SequenceCache
from lcpr_jax.data.kitti import sequence_dir
from lcpr_jax.data.prepare import check_settings, prepare_sequence
from lcpr_jax.data.range_cache import ensure_range_images, range_image_params
from lcpr_jax.data.readers import read_configured_sequence
from lcpr_jax.errors import ConfigError


def cache_root(data_config) -> Path:
    """`data.cache_dir`, or `<data.root>/cache` when it is empty."""
    return Path(data_config.cache_dir or Path(data_config.root) / "cache")


def _marker(root: Path, sequence: str) -> dict | None:
    """The `synthetic.json` the generator left beside `sequence`: None when there is none,
    {} when it cannot be read (it then says nothing a town can be matched with)."""
    marker = sequence_dir(root, sequence) / "synthetic.json"
    if not marker.is_file():
        return None
    try:
        return json.loads(marker.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def _of_current_world(made: dict) -> bool:
    """Whether a marker's town is complete and of this world version and sensor: worlds made
    before the realistic sensors (no "sensor") or of an older world version (another town for
    the same arguments) are made again."""
    from lcpr_jax.data.synthetic.generator import WORLD_VERSION

    complete = made.get("complete") is True
    return complete and made.get("sensor") == "real" and made.get("world_version") == WORLD_VERSION


def _same_town(made: dict, preset: str, seed: int, num_frames: int) -> bool:
    """Whether a marker's town is the one these arguments make (none along a route file)."""
    asked = (preset, seed, num_frames)
    made_with = (made.get("preset"), made.get("seed"), made.get("num_frames"))
    return made_with == asked and not made.get("route_file")


def _synthetic_complete(root: Path, sequence: str, preset: str, seed: int, num_frames: int) -> bool:
    """True when a generated sequence has all its files (a generator run was not cut short)
    and, where the generator left its `synthetic.json`, was made with these arguments."""
    seq = sequence_dir(root, sequence)
    poses = root / "poses" / f"{sequence}.txt"
    if not (poses.is_file() and (seq / "calib.txt").is_file() and (seq / "times.txt").is_file()):
        return False
    made = _marker(root, sequence)
    if made is not None and not (
        _of_current_world(made) and _same_town(made, preset, seed, num_frames)
    ):
        return False
    num_poses = sum(1 for line in poses.read_text().splitlines() if line.strip())
    return (
        num_poses == num_frames
        and len(list((seq / "velodyne").glob("*.bin"))) == num_frames
        and len(list((seq / "image_2").glob("*.png"))) == num_frames
    )


def _another_town(root: Path, sequence: str, preset: str, seed: int, num_frames: int) -> str:
    """ "urban-loop seed 0 with 400 frames" when `sequence` is a complete town of the current
    world made with other arguments, else "" (none there, cut short, or of an older world
    version or sensor, which are generated again; the same town, incomplete on disk)."""
    made = _marker(root, sequence)
    if not made or not _of_current_world(made) or _same_town(made, preset, seed, num_frames):
        return ""
    route = f" along {made['route_file']}" if made.get("route_file") else ""
    return (
        f"{made.get('preset')} seed {made.get('seed')} with {made.get('num_frames')} frames{route}"
    )


def ensure_synthetic(data_config, sequences, progress: bool = True) -> None:
    """Generates every requested synthetic sequence not yet complete under `data.root`."""
    root = Path(data_config.root)
    specs = {str(spec[0]): spec for spec in data_config.synthetic_sequences}
    for name in sequences:
        if name not in specs:
            raise ConfigError(
                f"sequence {name!r}: not in data.synthetic_sequences {sorted(specs)}, "
                "expected one of them for data.format 'synthetic'"
            )
        _, preset, seed, num_frames = specs[name]
        if _synthetic_complete(root, name, preset, int(seed), int(num_frames)):
            continue
        other = _another_town(root, name, preset, int(seed), int(num_frames))
        if other:
            # Generating would delete it: another config's town (tiny's 120 frames where the
            # demo's 400 are) is data a user made, and the two configs would take turns.
            raise ConfigError(
                f"{sequence_dir(root, name)}: holds {other}, but data.synthetic_sequences asks "
                f"for {preset} seed {seed} with {num_frames} frames; give this config another "
                "data.root, or delete that folder to generate it again"
            )
        from lcpr_jax.data.synthetic import generate  # lazily: it needs Open3D

        quiet = {} if progress else {"progress": False}  # contract 3 plus its progress switch
        generate(root, name, preset, int(seed), int(num_frames), **quiet)


def ensure_caches(data_config, sequences, progress: bool = True) -> list[SequenceCache]:
    """Opens the caches of `sequences`, generating (format "synthetic") and preparing
    whatever is missing first (with the full scans' range images when `data.range_image`
    asks); a second call only checks and opens them."""
    sequences = [str(s) for s in sequences]
    range_params = range_image_params(data_config)  # also checks the settings before any work
    if data_config.format == "synthetic":
        # Sizes first: a world generated for minutes, then refused, is time lost (a LiDAR-only
        # reader's image_size is checked when its sequences turn out to have no image).
        check_settings(
            tuple(data_config.image_size),
            int(data_config.num_points),
            float(data_config.max_range),
            int(data_config.get("seed", 0)),
        )
        ensure_synthetic(data_config, sequences, progress)
    caches = []
    for name in sequences:
        seq = read_configured_sequence(data_config, name)
        cache = prepare_sequence(
            seq,
            cache_root(data_config),
            image_size=tuple(data_config.image_size),
            num_points=int(data_config.num_points),
            max_range=float(data_config.max_range),
            ground_normalise=bool(data_config.ground_normalise),
            seed=int(data_config.get("seed", 0)),
            progress=progress,
        )
        if range_params is not None:
            ensure_range_images(cache, seq, range_params, progress)
        caches.append(cache)
    return caches


def val_splits(data_config) -> list[tuple[str, str]]:
    """`data.val_splits` as (database, queries) name pairs (ConfigError naming a bad one)."""
    out = []
    for pair in data_config.get("val_splits", ()) or ():
        if len(pair) != 2:
            raise ConfigError(
                f"data.val_splits entry {tuple(pair)}: expected (database, queries) sequences"
            )
        out.append((str(pair[0]), str(pair[1])))
    return out
