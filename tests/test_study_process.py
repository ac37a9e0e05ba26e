"""The study's analysis in a second process and the report's figures in forked ones
(`phantomjam study`): the same files as the analysis in the study's own process, and no process
left behind when the study is killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

from conftest import SMALL_STUDY
from phantomjam.study.process import analysis_process

# A fresh interpreter (JAX not yet started, as in the command): the small study analysed in the
# second process.
IN_PROCESS = textwrap.dedent(
    """
    import sys
    from phantomjam.study import load_study_config, run_study
    from phantomjam.study.process import analysis_process
    with analysis_process(tables=False) as analyser:  # as the command line runs it
        assert analyser is not None
        assert run_study(load_study_config(overrides=sys.argv[2:]), sys.argv[1], progress=False,
                         analyser=analyser) is None
    # the analysis stack, pandas included, stays in the second process
    assert not {"scipy", "matplotlib", "pandas"} & set(sys.modules), sorted(sys.modules)
    """
)

KILLED = textwrap.dedent(
    """
    import os, signal
    from phantomjam.study.process import analysis_process
    with analysis_process() as analyser:
        print(analyser.pid, flush=True)  # once the analysis stack is imported
        os.kill(os.getpid(), signal.SIGKILL)
    """
)


def test_the_second_process_writes_what_the_study_process_writes(small_study, tmp_path):
    out = tmp_path / "study"
    r = subprocess.run(
        [sys.executable, "-c", IN_PROCESS, str(out), *SMALL_STUDY], capture_output=True
    )
    assert r.returncode == 0, r.stderr.decode()[-2000:]
    for name in ("metrics.csv", "stats.csv", "findings.csv", "sessions.csv"):
        assert (out / name).read_bytes() == (small_study.directory / name).read_bytes(), name
    # the figures made in forked processes there, one after another in this process here
    figures = sorted(p.name for p in (small_study.directory / "figures").iterdir())
    assert sorted(p.name for p in (out / "figures").iterdir()) == figures
    for name in figures:
        got, want = (
            (out / "figures" / name).read_bytes(),
            (small_study.directory / "figures" / name).read_bytes(),
        )
        assert got == want, name


def test_a_killed_study_leaves_no_analysis_process():
    proc = subprocess.Popen([sys.executable, "-c", KILLED], stdout=subprocess.PIPE, text=True)
    pid = int(proc.stdout.readline())
    assert proc.wait(timeout=120) == -9
    proc.stdout.close()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    os.kill(pid, signal.SIGKILL)
    raise AssertionError(f"analysis process {pid} outlived the study it served")


def test_no_second_process_once_jax_has_started():
    import jax  # noqa: F401  (started by this test session's engine tests too)

    with analysis_process() as analyser:
        assert analyser is None  # a fork after JAX's threads started is unsafe: analysed inline
