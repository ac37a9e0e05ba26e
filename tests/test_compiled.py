"""The batch program kept on disk (phantomjam.engine.compiled): a second process loads it
without tracing the session and computes the same bits; a damaged file is compiled again and
replaced; with the cache off nothing is stored. Each case is a fresh interpreter, as a second
``phantomjam study`` is."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

from phantomjam.engine import compiled

# Two short haptic sessions in one batch: the digest of every recorded signal, how often the
# session was traced (engine.session.run runs only while tracing), and the stored files.
BATCH = textwrap.dedent(
    """
    import hashlib, json, sys
    import numpy as np
    from phantomjam.devices import configure, settings
    configure()
    import phantomjam.engine.session as session
    from phantomjam import load_scenario, simulate_batch
    from phantomjam.engine import compiled

    traced = []
    run = session.run
    session.run = lambda *a, **k: traced.append(1) or run(*a, **k)
    scenarios = [load_scenario(overrides=["time.duration_s=4", "ego.condition=haptic"], seed=s)
                 for s in (1, 2)]
    digest = hashlib.sha256()
    for rec in simulate_batch(scenarios):
        for table in (rec.traffic, rec.ego):
            for name in sorted(table):
                digest.update(name.encode() + np.ascontiguousarray(table[name]).tobytes())
    cache = settings().compilation_cache
    folder = None if cache is None else cache / compiled.FOLDER
    files = sorted(p.name for p in folder.iterdir()) if folder and folder.exists() else []
    print(json.dumps([digest.hexdigest(), len(traced), files]))
    """
)


def _batch(cache) -> tuple[str, int, list[str]]:
    env = {**os.environ, "PHANTOMJAM_JAX_CACHE": str(cache)}
    done = subprocess.run(
        [sys.executable, "-c", BATCH], env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    digest, traced, files = json.loads(done.stdout.strip().splitlines()[-1])
    return digest, traced, files


def test_a_second_process_loads_the_program_and_computes_the_same_bits(tmp_path):
    cache = tmp_path / "cache"
    first = _batch(cache)
    assert first[1] >= 1 and first[2]  # traced, compiled and stored
    second = _batch(cache)
    assert second == (first[0], 0, first[2])  # loaded: not traced, nothing new stored
    assert _batch("off")[0] == first[0]  # the plain jit's result


def test_a_damaged_program_file_is_compiled_again_and_replaced(tmp_path):
    cache = tmp_path / "cache"
    digest, _, files = _batch(cache)
    folder = cache / compiled.FOLDER
    for name in files:
        (folder / name).write_bytes(b"not a program")
    again = _batch(cache)
    assert again[0] == digest and again[1] >= 1
    assert all((folder / name).read_bytes() != b"not a program" for name in files)
    assert _batch(cache)[1] == 0  # the replaced files load


def test_the_key_tells_apart_what_the_program_is_compiled_for():
    import jax
    import numpy as np

    f = jax.jit(lambda x, n: x * n, static_argnums=(1,))

    def key(jitted, static, dynamic):
        leaves, tree = jax.tree.flatten(dynamic)
        return compiled._key(jitted, static, tree, tuple(map(compiled._aval, leaves)))

    x = np.zeros(3, np.float32)
    assert key(f, [2], (x,)) == key(f, [2], (np.ones(3, np.float32),))  # values: no
    assert key(f, [2], (x,)) != key(f, [3], (x,))  # a static argument
    assert key(f, [2], (x,)) != key(f, [2], (np.zeros(4, np.float32),))  # a shape
    assert key(f, [2], (x,)) != key(f, [2], (np.zeros(3, np.float64),))  # a dtype

    def policy():
        pass

    # a function by its name, not its address
    assert compiled._describe(policy) == f"{__name__}.{policy.__qualname__}"
