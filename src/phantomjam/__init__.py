"""phantomjam: haptic shared control against phantom traffic jams, simulated on a ring road.

>>> import phantomjam
>>> rec = phantomjam.simulate(phantomjam.load_scenario(overrides=["time.duration_s=10"]))
>>> rec.traffic["speed_mps"].shape
(100, 21)
"""

from phantomjam.engine.devices import compile_loops_whole, use_all_cpu_cores

# One XLA CPU device per core, so that batches use the whole machine, and every loop compiled
# as one function (harmless on a GPU; if the embedding program has already started JAX, the
# devices stay as they are and a warning says that the loops cannot be compiled whole).
compile_loops_whole(jax_started=use_all_cpu_cores())

from phantomjam.config import ConfigError, Scenario, load_scenario, with_updates  # noqa: E402
from phantomjam.recording import Recording, RecordingError, Summary  # noqa: E402
from phantomjam.simulation import simulate, simulate_batch, summarize_batch  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "Recording",
    "RecordingError",
    "Scenario",
    "Summary",
    "load_scenario",
    "simulate",
    "simulate_batch",
    "summarize_batch",
    "with_updates",
]
