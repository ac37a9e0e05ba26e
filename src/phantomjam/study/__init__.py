"""The seed's experiment in software: protocol, metrics, statistics and report.

>>> from phantomjam.study import mcnemar
>>> round(mcnemar(7, 0)["statistic"], 6), round(mcnemar(7, 0)["p"], 6)
(5.142857, 0.023342)
"""

from phantomjam.study.config import StudyConfig, load_study_config
from phantomjam.study.runner import analyse, run_study
from phantomjam.study.stats import mcnemar, paired_t

__all__ = ["StudyConfig", "analyse", "load_study_config", "mcnemar", "paired_t", "run_study"]
