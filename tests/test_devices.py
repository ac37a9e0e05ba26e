"""How the engine asks XLA to compile loops whole (phantomjam.engine.devices)."""

import os
import subprocess
import sys

import pytest

from phantomjam.engine.devices import WHOLE_LOOP_BYTES, compile_loops_whole

OPTION = f"xla_cpu_small_while_loop_byte_threshold={WHOLE_LOOP_BYTES}"


@pytest.mark.parametrize(
    ("before", "after"),
    [
        (None, f"--xla_backend_extra_options={OPTION}"),
        ("--xla_dump_to=/tmp/x", f"--xla_dump_to=/tmp/x --xla_backend_extra_options={OPTION}"),
        # another backend option is kept, and the threshold joins it
        ("--xla_backend_extra_options=a=1", f"--xla_backend_extra_options=a=1,{OPTION}"),
        # a threshold the user chose wins
        (
            "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=5",
            "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=5",
        ),
    ],
)
def test_compile_loops_whole_adds_its_option_once(monkeypatch, before, after):
    if before is None:
        monkeypatch.delenv("XLA_FLAGS", raising=False)
    else:
        monkeypatch.setenv("XLA_FLAGS", before)
    compile_loops_whole()
    compile_loops_whole()  # idempotent
    assert os.environ["XLA_FLAGS"] == after


def _import_after_jax_started(env_flags: str | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    if env_flags is not None:
        env["XLA_FLAGS"] = env_flags
    code = "import jax.numpy as jnp; jnp.ones(1).block_until_ready(); import phantomjam"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)


def test_importing_after_jax_started_warns_that_loops_are_not_compiled_whole():
    late = _import_after_jax_started(None)
    assert late.returncode == 0, late.stderr
    assert "imported after JAX had started" in late.stderr
    # with the option already in XLA_FLAGS nothing is lost, and nothing is said
    ready = _import_after_jax_started(f"--xla_backend_extra_options={OPTION}")
    assert ready.returncode == 0, ready.stderr
    assert "imported after JAX had started" not in ready.stderr
