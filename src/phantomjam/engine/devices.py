"""How the engine uses the host: every CPU core, and each loop compiled whole.

Batches are spread over every CPU core: XLA runs one CPU device per thread, so the host is split
into one device per core and a batch is sharded along its run axis. A GPU, when present, is one
device and takes the whole batch.

Loops are compiled whole (:func:`compile_loops_whole`): by default XLA's CPU compiler runs the body
of a ``while`` loop as a sequence of small kernels, each dispatched on its own (≈ 40 ns each). The
ego's 1 kHz pedal loop is ≈ 35 such kernels of a few scalar operations, so dispatch, not
arithmetic, set its cost: ≈ 1 µs a substep, 0.5–1 s a session. XLA's small-while-loop hoisting
compiles a loop whose state is at most a threshold of bytes into one function instead; with the
threshold above any state of a session or a batch shard, a single session runs ≈ 7–10× faster
(docs/performance.md). It changes how the program is compiled, not what it computes."""

from __future__ import annotations

import os
import warnings

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

_WHOLE_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
WHOLE_LOOP_BYTES = 1_000_000_000  # above the loop state of any session or batch shard


def compile_loops_whole(jax_started: bool = False) -> None:
    """Ask XLA's CPU compiler to compile every loop up to :data:`WHOLE_LOOP_BYTES` of state as
    one function, through ``XLA_FLAGS`` (read once, when JAX starts its backends; a threshold
    the user already set there is kept). ``jax_started``: JAX's backends are already running,
    so the option can no longer take effect — warn, since the pedal loop then runs ≈ 10×
    slower (same results)."""
    flags = os.environ.get("XLA_FLAGS", "").split()
    if any(_WHOLE_LOOP_OPTION in f for f in flags):
        return
    if jax_started:
        warnings.warn(
            "phantomjam was imported after JAX had started, so XLA compiles its loops as many "
            "small kernels (the 1 kHz pedal loop ≈ 10× slower, same results). Import phantomjam "
            "first, or start Python with XLA_FLAGS=--xla_backend_extra_options="
            f"{_WHOLE_LOOP_OPTION}={WHOLE_LOOP_BYTES}",
            stacklevel=3,
        )
        return
    option = f"{_WHOLE_LOOP_OPTION}={WHOLE_LOOP_BYTES}"
    extra = "--xla_backend_extra_options="
    for i, f in enumerate(flags):
        if f.startswith(extra):
            flags[i] = f"{f},{option}" if f != extra else f + option
            break
    else:
        flags.append(extra + option)
    os.environ["XLA_FLAGS"] = " ".join(flags)


def use_all_cpu_cores() -> bool:
    """Ask for one CPU device per core; a no-op once JAX's backends have started. Returns
    whether they had (then nothing changed)."""
    try:
        jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)
    except RuntimeError:  # backends already initialised: keep what they have
        return True
    return False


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
