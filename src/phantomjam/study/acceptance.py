"""Van der Laan acceptance scale (Van der Laan, Heino & De Waard 1997; seed App. C and E).

Nine items, each ticked on a five-box scale between two words; the seed's form (App. E) lists
USEFUL…USELESS, PLEASANT…UNPLEASANT, BAD…GOOD, NICE…ANNOYING, EFFECTIVE…SUPERFLUOUS,
IRRITATING…LIKEABLE, ASSISTING…WORTHLESS, UNDESIRABLE…DESIRABLE, RAISING AWARENESS…
SLEEP-INDUCING (Van der Laan's "raising alertness"; the seed's form prints "awareness").
Answers are coded −2 (left box) … +2 (right box). Scoring multiplies the nine answers by a
sign vector so that +2 is always the positive word, then usefulness = mean of items 1, 3, 5,
7, 9 and satisfaction = mean of items 2, 4, 6, 8 (each in −2…+2).

* ``standard``: the positive word is on the left except in items 3, 6 and 8, which are mirrored:
  signs [−1, −1, +1, −1, −1, +1, −1, +1, −1];
* ``seed``: the seed's vector [−1, −1, +1, −1, −1, +1, −1, −1, −1] (App. C), which also flips
  item 8 although DESIRABLE is on its right — kept only to reproduce the seed's numbers.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from phantomjam.io import DataFileError, read_csv

if TYPE_CHECKING:
    import pandas as pd

ITEMS = tuple(f"item{i}" for i in range(1, 10))
# The form's word pairs (left box −2 … right box +2), as printed in the seed's App. E.
WORD_PAIRS = (
    ("USEFUL", "USELESS"),
    ("PLEASANT", "UNPLEASANT"),
    ("BAD", "GOOD"),
    ("NICE", "ANNOYING"),
    ("EFFECTIVE", "SUPERFLUOUS"),
    ("IRRITATING", "LIKEABLE"),
    ("ASSISTING", "WORTHLESS"),
    ("UNDESIRABLE", "DESIRABLE"),
    ("RAISING AWARENESS", "SLEEP-INDUCING"),
)
SIGN_VECTORS = {
    "standard": (-1, -1, 1, -1, -1, 1, -1, 1, -1),
    "seed": (-1, -1, 1, -1, -1, 1, -1, -1, -1),
}
USEFULNESS_ITEMS = (1, 3, 5, 7, 9)
SATISFACTION_ITEMS = (2, 4, 6, 8)


def score(answers: pd.DataFrame, sign_vector: str = "standard") -> pd.DataFrame:
    """Usefulness and satisfaction per row of ``answers`` (columns participant, system,
    item1…item9)."""
    if sign_vector not in SIGN_VECTORS:
        raise ValueError(f"sign_vector {sign_vector!r} unknown (allowed: standard, seed)")
    x = answers[list(ITEMS)].to_numpy(float) * np.asarray(SIGN_VECTORS[sign_vector], float)
    out = answers[["participant", "system"]].copy()
    out["usefulness"] = x[:, [i - 1 for i in USEFULNESS_ITEMS]].mean(axis=1)
    out["satisfaction"] = x[:, [i - 1 for i in SATISFACTION_ITEMS]].mean(axis=1)
    return out


def read_answers(path: str | Path) -> pd.DataFrame:
    """Read an answers CSV; a missing file, a missing column or an answer outside −2…+2 is an
    error that names the file (and the row)."""
    import pandas as pd

    p = Path(path)
    df = read_csv(p, ("participant", "system", *ITEMS))
    vals = df[list(ITEMS)].apply(pd.to_numeric, errors="coerce")
    bad = vals.isna().any(axis=1) | ~vals.isin([-2, -1, 0, 1, 2]).all(axis=1)
    if bad.any():
        row = int(np.flatnonzero(bad.to_numpy())[0]) + 2  # 1-based, after the header
        raise DataFileError(f"{p} line {row}: answers must be integers in −2…+2")
    dup = df.duplicated(["participant", "system"])
    if dup.any():
        row = int(np.flatnonzero(dup.to_numpy())[0]) + 2
        raise DataFileError(f"{p} line {row}: a second answer of the same participant and system")
    df[list(ITEMS)] = vals.astype(int)
    df["system"] = df["system"].astype(str)
    return df
