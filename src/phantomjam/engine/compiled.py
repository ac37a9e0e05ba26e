"""The batch program kept on disk as a compiled executable, loaded without tracing.

JAX's persistent compilation cache (:mod:`phantomjam.devices`) spares XLA's compilation, but a
new process still traces the session, lowers it to StableHLO and hashes that to find the entry:
≈ 2 s of a study's first engine call on a 2-core machine, twice the call itself. Here the
compiled batch program is serialized (``jax.experimental.serialize_executable``) into the same
cache folder, under a key of everything it is compiled from — phantomjam's source, JAX's
versions and configuration, XLA's flags, the host's CPU and devices, the static structure and
the arguments' shapes, dtypes and placement — and a later process loads it in ≈ 0.25 s.

An executable that JAX loaded from its own cache does not serialize whole again (XLA:CPU leaves
kernels out), so the program stored here is always compiled afresh: under compile options of
its own (a key JAX's plain calls never use) and with JAX's cache kept from storing it. A file
that does not load (corrupt, or written by another version) is compiled again and replaced; one
not loaded for 30 days is removed; deleting the folder is always safe.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.metadata
import math
import os
import pickle
import platform
import sys
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from phantomjam import devices
from phantomjam.io import atomic_write_bytes

FOLDER = "phantomjam-executables"
# JAX monitoring events (jax.monitoring listeners see them as JAX's own): a program loaded from
# the folder, and the seconds its load took
LOADED_EVENT = "/phantomjam/executables/loaded"
LOAD_DURATION_EVENT = "/phantomjam/executables/load_duration"
# The compile options of the stored programs: XLA's default, named, so that their key in JAX's
# own cache is one no plain call shares (see the module's docstring).
OPTIONS = {"xla_embed_ir_in_executable": False}

# this process's programs by signature (the function, its static arguments, the arguments'
# tree and avals): a dictionary look-up per call, ≈ the cost of a jitted call's own dispatch
_loaded: dict[tuple, Any] = {}
KEEP_UNUSED_DAYS = 30  # a stored program not loaded for this long is removed
_jax_cache_hits = [0]


def _count_hits(event: str, **_) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _jax_cache_hits[0] += 1


jax.monitoring.register_event_listener(_count_hits)


def call(jitted, *args, static_argnums: tuple[int, ...]):
    """``jitted(*args)`` (``static_argnums`` as in its ``jax.jit``) from an executable kept on
    disk, compiled and stored on first use; a plain call where the compilation cache is off
    (``devices.configure(compilation_cache=False)``)."""
    cache = devices.ensure_configured().compilation_cache
    if cache is None:
        return jitted(*args)
    dynamic = tuple(a for i, a in enumerate(args) if i not in static_argnums)
    static = [args[i] for i in static_argnums]
    leaves, tree = jax.tree.flatten(dynamic)
    avals = tuple(map(_aval, leaves))
    signature = (jitted, *static, tree, *avals)
    program = _loaded.get(signature)
    if program is None:
        path = cache / FOLDER / f"{_key(jitted, static, tree, avals)}.bin"
        start = time.perf_counter()
        program = _load(path)
        if program is not None:
            jax.monitoring.record_event(LOADED_EVENT)
            jax.monitoring.record_event_duration_secs(
                LOAD_DURATION_EVENT, time.perf_counter() - start
            )
        else:
            program = _compile_and_store(jitted, args, path)
        _loaded[signature] = program
    return program(*dynamic)


def stored(fn):
    """``jax.jit(fn)`` whose programs are kept on disk (:func:`call`): for the small host-side
    helpers that prepare a batch (each compiles in ≈ 0.05–0.25 s, under JAX's cache's
    threshold, in every process). A call costs ≈ 30 µs more than a jitted one's (a
    ``jax.stages.Compiled`` checks its arguments in Python): ≈ 0.1 s for a batch of 1024
    sessions, against ≈ 0.5 s of compiling saved in every process."""
    jitted = jax.jit(fn)

    @functools.wraps(fn)
    def run(*args):
        return call(jitted, *args, static_argnums=())

    return run


def _load(path: Path):
    from jax.experimental.serialize_executable import deserialize_and_load

    try:
        payload, in_tree, out_tree, device_ids = pickle.loads(path.read_bytes())
        by_id = {d.id: d for d in jax.devices()}
        on = [by_id[i] for i in device_ids]
        program = deserialize_and_load(payload, in_tree, out_tree, execution_devices=on)
        with contextlib.suppress(OSError):
            os.utime(path)  # used now (see _prune)
        return program
    except Exception:  # noqa: BLE001  (none yet, or unreadable: compile again, replace it)
        return None


def _compile_and_store(jitted, args: tuple, path: Path):
    from jax.experimental.serialize_executable import serialize

    hits = _jax_cache_hits[0]
    min_time = jax.config.values["jax_persistent_cache_min_compile_time_secs"]
    jax.config.update("jax_persistent_cache_min_compile_time_secs", math.inf)
    try:
        program = jitted.lower(*args).compile(compiler_options=OPTIONS)
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", min_time)
    if _jax_cache_hits[0] == hits:  # compiled here, not loaded: it serializes whole
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            shardings = jax.tree.leaves(program.output_shardings)
            device_ids = sorted({d.id for sh in shardings for d in sh.device_set})
            atomic_write_bytes(path, pickle.dumps((*serialize(program), device_ids)))
            _prune(path.parent)
        except Exception:  # noqa: BLE001  (a full or read-only folder, a program that does not
            pass  # serialize, say with a host callback: it still runs, compiled each process)
    return program


def _prune(folder: Path) -> None:
    """Remove the programs not used for :data:`KEEP_UNUSED_DAYS` (each load marks its file
    used): every edit of phantomjam's source makes new keys, and the old files would pile up."""
    oldest = time.time() - KEEP_UNUSED_DAYS * 86400
    for old in folder.glob("*.bin"):
        with contextlib.suppress(OSError):
            if old.stat().st_mtime < oldest:
                old.unlink()


def _key(jitted, static: list, tree, avals: tuple) -> str:
    """The file name of a program: a hash of everything it is compiled from."""
    parts = (_host(), _name(jitted), *map(_describe, static), str(tree), repr(avals))
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


def _aval(x) -> tuple:
    """An argument as the program sees it: shape, dtype (a Python number's by NumPy's rule)
    and placement."""
    dtype = x.dtype if hasattr(x, "dtype") else np.result_type(x)
    return np.shape(x), dtype, getattr(x, "sharding", None)


def _name(fn) -> str:
    return f"{fn.__module__}.{fn.__qualname__}"


def _describe(x) -> str:
    """A static argument as the key sees it: a function by its name (its repr holds an
    address), anything else (a frozen dataclass, a flag) by its repr."""
    return _name(x) if callable(x) and hasattr(x, "__qualname__") else repr(x)


@functools.cache
def _host() -> str:
    """What every program of this process is compiled from besides its arguments."""
    source = hashlib.sha256()
    package = Path(__file__).parents[1]
    for path in sorted(package.rglob("*.py")):
        source.update(str(path.relative_to(package)).encode() + b"\0" + path.read_bytes())
    backend = jax.devices()[0].client
    return "\n".join((
        source.hexdigest(),
        jax.__version__,
        importlib.metadata.version("jaxlib"),
        sys.version,
        os.environ.get("XLA_FLAGS", ""),
        repr(OPTIONS),
        _jax_settings(),
        f"{backend.platform} {backend.platform_version} {jax.device_count()}",
        platform.machine(),
        _cpu_flags(),
    ))  # fmt: skip


def _jax_settings() -> str:
    """JAX's configuration (x64, the PRNG, precision, …) but its cache and logging settings,
    which change where programs are kept and what is printed, not what they compute."""
    kept = sorted((k, v) for k, v in jax.config.values.items() if not ("cache" in k or "log" in k))
    return repr(kept)


def _cpu_flags() -> str:
    """The host CPU's model and features (XLA:CPU compiles for them)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            lines = [line for line in f if line.startswith(("model name", "flags"))]
        return "".join(lines[:2])
    except OSError:
        return platform.processor()
