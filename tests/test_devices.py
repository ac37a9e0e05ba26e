"""How the engine asks XLA to compile loops whole (phantomjam.engine.devices)."""

import os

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
