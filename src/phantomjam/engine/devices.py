"""Spread batches over every CPU core: XLA runs one CPU device per thread, so the host is
split into one device per core and a batch is sharded along its run axis.

A GPU, when present, is one device and takes the whole batch."""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def use_all_cpu_cores() -> None:
    """Ask for one CPU device per core; a no-op once JAX's backends have started."""
    try:
        jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)
    except RuntimeError:  # backends already initialised: keep what they have
        pass


def shard_batch(tree, batch: int):
    """Place a batch tree (leading axis = runs) across the default backend's devices.
    Returns (tree, padded batch size); the batch is padded by repeating its last run."""
    devices = jax.devices()
    n = len(devices)
    if n == 1:
        return tree, batch
    padded = -(-batch // n) * n
    if padded != batch:
        tree = jax.tree.map(
            lambda x: np.concatenate([x, np.repeat(x[-1:], padded - batch, axis=0)]), tree
        )
    sharding = NamedSharding(Mesh(np.array(devices), ("run",)), PartitionSpec("run"))
    return jax.device_put(tree, sharding), padded
