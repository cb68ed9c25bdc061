"""`train_and_evaluate(config, workdir)`: data, state, resume, steps, validation, checkpoints.

Order of events per step: train step -> finiteness check -> log -> validation (when
due) -> checkpoint (when due). A run killed at any point and started again with the
same command restores the latest checkpoint (train state, data iterator position,
RNG key) and ends with the same parameters as an uninterrupted run.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

from lcpr_jax import multihost
from lcpr_jax.data.pipeline import val_splits
from lcpr_jax.errors import ConfigError, TrainingError
from lcpr_jax.models import build_model
from lcpr_jax.models.descriptor_branches import descriptor_branches
from lcpr_jax.models.inputs import check_lidar_only
from lcpr_jax.retrieval.eval_settings import check_loop_length
from lcpr_jax.runs.checkpoints import LATEST_DIR, Checkpoints
from lcpr_jax.runs.config_store import write_config
from lcpr_jax.train import warm_start
from lcpr_jax.train.devices import make_driver
from lcpr_jax.train.metrics_log import MetricsLog
from lcpr_jax.train.module_lr import describe_scales, module_scales, with_module_scales
from lcpr_jax.train.preflight import check_before_data
from lcpr_jax.train.state import create_train_state, init_variables, make_optimizer, make_schedule
from lcpr_jax.train.steps import make_train_step


def _open_caches(data_config, sequences):
    from lcpr_jax.data.pipeline import ensure_caches

    if not sequences:
        return []
    # Process 0 generates/caches first, so processes sharing a disk never write one file.
    name = "caches-" + "-".join(str(s) for s in sequences)
    return multihost.main_first(name, lambda: ensure_caches(data_config, tuple(sequences)))


def validate(model, variables, caches, config, forward=None) -> dict:
    """Mean over `caches` of max F1 and Recall@1 (DESIGN.md section 3) of the global
    descriptor, and `val_max_f1_<branch>` of each branch descriptor when `forward` returns
    {"global": ..., branch: ...} (`_make_val_forward`). An item of `caches` is a cache
    (`loop` protocol on it) or a (database, queries) pair of caches (`split` protocol,
    `data.val_splits`)."""
    from lcpr_jax.embed import embed_sequence, make_forward
    from lcpr_jax.retrieval.metrics import loop_closure_pr, split_pr

    forward = forward or make_forward(model)

    def embed(cache):
        out = embed_sequence(
            model, variables, cache, config.data, config.eval.batch_size, False, forward=forward
        )
        return out if isinstance(out, dict) else {"global": out}

    scores: dict[str, list] = {}
    for item in caches:
        if isinstance(item, tuple):
            db, queries = item
            db_out, q_out = embed(db), embed(queries)
            results = {
                name: split_pr(
                    db_out[name],
                    np.asarray(db.positions),
                    q_out[name],
                    np.asarray(queries.positions),
                    d_pos=config.eval.d_pos,
                )  # fmt: skip
                for name in q_out
            }
        else:
            results = {
                name: loop_closure_pr(
                    desc,
                    np.asarray(item.positions),
                    d_pos=config.eval.d_pos,
                    min_gap=config.eval.min_gap,
                )  # fmt: skip
                for name, desc in embed(item).items()
            }
        for name, result in results.items():
            key = "val_max_f1" if name == "global" else f"val_max_f1_{name}"
            scores.setdefault(key, []).append(result.max_f1)
            if name == "global":
                scores.setdefault("val_recall@1", []).append(
                    result.recall_at.get("1", float("nan"))
                )
    return {k: float(np.mean(v)) for k, v in scores.items()}


def _make_val_forward(model, descriptor_of: tuple[str, ...] = ()):
    """A jitted forward giving the global descriptor and, for a model of several branches
    with `branch_descriptors`, each branch's (a collapsing or dominating branch shows).
    With `descriptor_of` (eval.branches) "global" is the descriptor of those branches, the
    one the best checkpoint is chosen by, and "all" the network's own."""
    from lcpr_jax.embed import descriptor_apply, make_forward

    branches = tuple(getattr(model, "branches", ()) or ())
    if len(branches) < 2 or not hasattr(model, "branch_descriptors"):
        return make_forward(model)
    own, chosen = descriptor_apply(model), descriptor_apply(model, descriptor_of)

    def forward(variables, images, points, **extra):
        out = {
            "global": chosen(variables, images, points, **extra),
            **model.apply(
                variables, images, points, train=False, method="branch_descriptors", **extra
            ),
        }
        if descriptor_of:
            out["all"] = own(variables, images, points, **extra)
        return out

    return make_forward(forward)


def _mine(model, variables, caches, batches, config, forward) -> tuple[float, dict]:
    """Embeds every training frame with `variables` (eval mode, sharded over processes) and
    hands `batches` each query's hardest negatives; returns (seconds, values to log)."""
    from lcpr_jax.data.mining import mine_hard
    from lcpr_jax.embed import embed_sequence

    start = time.perf_counter()
    desc = np.concatenate(
        [
            embed_sequence(
                model, variables, c, config.data, config.eval.batch_size, False, forward=forward
            )
            for c in caches
        ]
    )
    mined = mine_hard(
        batches.index,
        desc,
        int(config.data.get("hard_negative_pool", 10)),
        hard_positives=bool(config.data.get("hard_positives", False)),
    )
    batches.set_mined(mined)
    seconds = time.perf_counter() - start
    nearest = mined.negatives[:, 0]
    gap = np.linalg.norm(desc[batches.index.queries] - desc[nearest], axis=1)
    return seconds, {"mining_s": seconds, "mined_neg_dist": float(np.mean(gap))}


def train_and_evaluate(config, workdir: str | os.PathLike, *, train_caches=None, val_caches=None):
    """Trains `config` in `workdir`, resuming from its latest checkpoint when there is one.

    Args:
      config: the resolved ConfigDict (configs/default.py).
      workdir: output folder (config.json, metrics.jsonl, checkpoints/, best/).
      train_caches, val_caches: lists of SequenceCache to use instead of
        `data.train_sequences` / `data.val_sequences` (and `data.val_splits`) through
        `ensure_caches`; an item of val_caches may be a (database, queries) pair.
    Returns:
      dict with `step`, `best_max_f1`, and the last logged and validation values.
    Raises:
      ConfigError, CheckpointError, DataError, TrainingError (one sentence each).
    """
    from lcpr_jax.data.tuples import TupleBatches

    mining = check_before_data(config)  # seconds, where generating the data takes minutes
    workdir = Path(workdir)
    t = config.train
    ckpts = None
    if (workdir / LATEST_DIR).is_dir():  # resuming: a wrong --workdir fails before the data
        ckpts = Checkpoints(workdir, config)
        ckpts.check_compatible()
    main = multihost.is_main()  # only process 0 writes config, metrics and the bar

    if train_caches is None:
        train_caches = _open_caches(config.data, config.data.train_sequences)
    if val_caches is None:
        val_caches = _open_caches(config.data, config.data.val_sequences)
        splits = val_splits(config.data)
        if splits:
            opened = _open_caches(config.data, [s for pair in splits for s in pair])
            val_caches = [*val_caches, *zip(opened[::2], opened[1::2], strict=True)]
    batches = TupleBatches(
        train_caches,
        config.data,
        t.batch_size // jax.process_count(),
        seed=int(config.seed) + jax.process_index(),
        shuffle=True,
    )
    steps_per_epoch = len(batches)
    if steps_per_epoch == 0:
        raise ConfigError(
            f"train.batch_size={t.batch_size}: the training sequences give no full batch of tuples"
        )
    total_steps = int(t.max_steps) or int(t.num_epochs) * steps_per_epoch
    # Hard mining: refresh every `mining_every` steps (0: each epoch); the first span random.
    mining_every = int(t.get("mining_every", 0)) or steps_per_epoch

    schedule = make_schedule(t, total_steps)
    model = build_model(config.model)
    # eval.branches: the descriptor validation scores (checked by check_before_data).
    descriptor_of = descriptor_branches(config.eval, config.model, model)
    flat_val = [c for item in val_caches for c in (item if isinstance(item, tuple) else (item,))]
    for cache in [*train_caches, *flat_val]:  # a camera model on LiDAR-only data: one sentence
        if cache.lidar_only:
            check_lidar_only(model, cache.name, config.model.get("name", "lcpr"))
    for cache in val_caches:  # a validation that can only score 0 would pick no checkpoint
        if not isinstance(cache, tuple):
            check_loop_length(cache.name, len(cache), config.eval.min_gap)
    init_key, step_key = jax.random.split(jax.random.PRNGKey(int(config.seed)))
    variables = init_variables(model, init_key, config.data.image_size, config.data.num_points)
    if t.get("init_from") and ckpts is None:  # resuming restores this run's own weights
        source = warm_start.load_init_from(str(t.init_from))
        variables, copied = warm_start.warm_start(variables, source, str(t.init_from))
        if main:
            warm_start.describe(str(t.init_from), copied, variables)
    lr_scales = t.get("lr_scales", "")
    scales = module_scales(lr_scales, variables["params"].keys())
    tx = with_module_scales(make_optimizer(t, total_steps), scales)
    if main and lr_scales:
        describe_scales(lr_scales, scales)
    # The workdir is written only now, so a config the data refuses leaves nothing behind.
    if ckpts is None:
        ckpts = Checkpoints(workdir, config)
    if main:
        write_config(workdir, config)
    state = create_train_state(model, variables, tx)
    best_f1, last_val = -1.0, {}
    restored, meta = ckpts.restore(state)
    if restored is not None:
        state = restored
        batches.restore(meta["data"])
        step_key = np.asarray(meta["rng"], np.uint32)
        best_f1 = float(meta.get("best_max_f1", -1.0))
        last_val = meta.get("val", {})
    step = int(state.step)

    log = MetricsLog(workdir, resume_step=step) if main else _NoLog()
    driver = make_driver(make_train_step(config, schedule), t.driver, int(t.batch_size))
    dstate = driver.put_state(state)
    forward = mine_forward = None

    def local_variables():
        host = driver.get_state(dstate)
        variables = {"params": host.params, "batch_stats": host.batch_stats}
        if jax.process_count() > 1:  # each process embeds its frames locally
            variables = multihost.local_copy(variables)
        return variables

    def save(is_ckpt: bool, is_best: bool) -> None:
        host = driver.get_state(dstate)
        meta = {
            "data": batches.state(),
            "rng": np.asarray(jax.random.key_data(step_key) if _typed(step_key) else step_key)
            .astype(np.uint32)
            .tolist(),
            "best_max_f1": best_f1,
            "val": last_val,
        }
        if is_best:
            ckpts.save(step, host, meta, latest=is_ckpt, best=True)
        elif is_ckpt:
            ckpts.save(step, host, meta)

    bar = tqdm(
        total=total_steps,
        initial=step,
        desc="train",
        unit="step",
        dynamic_ncols=True,
        disable=not main,
    )
    sums, count, tick, last_val_step = {}, 0, None, -1
    last = {}
    try:
        while step < total_steps:
            epoch_batches = batches.iterate_epoch()
            for batch in epoch_batches:
                dstate, metrics = driver.step(dstate, driver.put_batch(batch), step_key)
                metrics = {k: float(v) for k, v in multihost.local_copy(metrics).items()}
                if not metrics.pop("finite"):
                    raise TrainingError(
                        f"step {step + 1}: loss {metrics['loss']} or gradient norm "
                        f"{metrics['grad_norm']} is not finite; stopped (checkpoints kept as of "
                        f"step {ckpts.latest_step()}); lower train.learning_rate or check the data"
                    )
                step += 1
                bar.update(1)
                if tick is None:  # the first step includes compilation: time from after it
                    tick = time.perf_counter()
                else:
                    count += 1
                    for k, v in metrics.items():
                        sums[k] = sums.get(k, 0.0) + v
                end_of_epoch = step % steps_per_epoch == 0
                if step % max(int(t.log_every), 1) == 0 or step == total_steps or step == 1:
                    now = time.perf_counter()
                    record = dict(metrics)
                    if count:
                        record = {k: v / count for k, v in sums.items()}
                        record["learning_rate"] = metrics["learning_rate"]
                        record["examples_per_s"] = count * t.batch_size / max(now - tick, 1e-9)
                    record["epoch"] = step / steps_per_epoch
                    log.write(step, record)
                    last = record
                    bar.set_postfix(loss=f"{record['loss']:.4f}")
                    sums, count, tick = {}, 0, now
                is_best = False
                due = t.eval_every and step % t.eval_every == 0
                if val_caches and (
                    due or (not t.eval_every and end_of_epoch) or step == total_steps
                ):
                    forward = forward or _make_val_forward(model, descriptor_of)
                    last_val = validate(model, local_variables(), val_caches, config, forward)
                    log.write(step, last_val)
                    last_val_step = step
                    if main:
                        bar.write(
                            f"step {step}: "
                            + ", ".join(f"{k} {v:.4f}" for k, v in last_val.items())
                        )
                    if last_val["val_max_f1"] > best_f1:
                        best_f1, is_best = last_val["val_max_f1"], True
                remine = mining == "hard" and step % mining_every == 0 and step < total_steps
                if remine:
                    # Batches made ahead used the old pool: stop this iteration first (its
                    # position is kept), mine, and start again from the next batch; before
                    # the checkpoint, so the checkpoint carries the new pool.
                    epoch_batches.close()
                    mine_forward = mine_forward or _make_forward(model)
                    seconds, mined_log = _mine(
                        model, local_variables(), train_caches, batches, config, mine_forward
                    )
                    log.write(step, mined_log)
                    if main:
                        bar.write(f"step {step}: mined hard negatives in {seconds:.1f} s")
                due = t.checkpoint_every and step % t.checkpoint_every == 0
                is_ckpt = bool(
                    due or (not t.checkpoint_every and end_of_epoch) or step == total_steps
                )
                if is_ckpt or is_best:
                    save(is_ckpt, is_best)
                if is_ckpt or is_best or last_val_step == step or remine:
                    tick = time.perf_counter()  # validation and saving are not throughput
                if step >= total_steps or remine:
                    break
    finally:
        bar.close()
        log.close()
        ckpts.close()
    return {"step": step, "best_max_f1": best_f1, **last, **last_val}


class _NoLog:
    """The metrics log of processes other than 0: they compute the same values."""

    def write(self, step: int, values: dict) -> None:
        pass

    def close(self) -> None:
        pass


def _typed(key) -> bool:
    return hasattr(key, "dtype") and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key)


def _make_forward(model):
    from lcpr_jax.embed import make_forward

    return make_forward(model)
