"""The protocol: who drives which condition in which order, and the scenario of each session.

* **Orders** (seed §III.1: "the order … varies per participant to eliminate learning effects"):
  with ``order = "balanced"`` participant i (1-based) drives the ((i − 1) mod k!)-th of the k!
  orders of the k conditions, listed lexicographically in the configured condition order. For
  3 conditions and 24 participants each of the 6 orders is driven by 4 participants; a count
  that is not a multiple of k! needs ``allow_unbalanced``, and then the first (N mod k!)
  orders have one participant more.
* **Participants**: each draws its parameters from the population with its own random stream,
  ``SeedSequence([seed, i])``, so participant i is the same person whatever N is, and keeps
  them in all its conditions (the design is paired). An entry with ``stream = k > 0`` draws
  from ``SeedSequence([seed, i, 1 + k])`` instead, and all ``groups`` entries share one group
  draw from ``SeedSequence([seed, i, 1])``: adding such entries leaves the other draws as
  they were. With fitted people (``population_file``, from ``phantomjam fit --population``)
  participant i then takes person ((i − 1) mod n)'s fitted parameters over its draws (the
  draws, and so every other parameter, stay the same).
* **Sessions**: the traffic's seed is the participant's too, the same in its three conditions
  (common random numbers: a paired comparison then sees the condition, not a different
  traffic draw). Manual sessions last ``session.duration_s``; haptic and automated ones fail at
  ``session.failure_s`` and end ``end_after_control_s`` after the driver regained control,
  at ``failure + after_failure_cap_s`` at the latest.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import TYPE_CHECKING

import numpy as np

from phantomjam.config import (
    FAILURE_CONDITIONS,
    ConfigError,
    Scenario,
    build,
    set_dotted,
    with_updates,
)
from phantomjam.study.config import StudyConfig

if TYPE_CHECKING:
    import pandas as pd


@dataclasses.dataclass(frozen=True)
class Participant:
    number: int  # 1-based, as in sub-01
    order: tuple[str, ...]
    parameters: dict[str, float]  # dotted scenario field → value
    seed: int

    @property
    def label(self) -> str:
        return f"sub-{self.number:02d}"


@dataclasses.dataclass(frozen=True)
class SessionPlan:
    participant: Participant
    condition: str
    position: int  # 1-based position in the participant's order
    scenario: Scenario

    @property
    def name(self) -> str:
        return f"{self.participant.label}_cond-{self.condition}"


def orders(cfg: StudyConfig) -> list[tuple[str, ...]]:
    if cfg.order == "fixed":
        return [tuple(cfg.conditions)]
    return list(itertools.permutations(cfg.conditions))


def participant(cfg: StudyConfig, number: int) -> Participant:
    """Participant ``number`` (1-based): its order, drawn parameters and seed, whatever N is."""
    all_orders = orders(cfg)
    ss = np.random.SeedSequence([cfg.seed, number])
    rng = np.random.default_rng(ss)
    # one group draw per participant for all 'groups' entries, from a stream of its own (so
    # the other draws are those of a population without groups)
    group_u = float(np.random.default_rng(np.random.SeedSequence([cfg.seed, number, 1])).random())

    streams = {0: rng}  # one generator per stream: entries sharing one draw in turn from it

    def stream(k: int):
        if k not in streams:
            streams[k] = np.random.default_rng(np.random.SeedSequence([cfg.seed, number, 1 + k]))
        return streams[k]

    params = {
        key: cfg.population[key].draw(stream(cfg.population[key].stream), group_u)
        for key in sorted(cfg.population)
    }
    if cfg.people:  # fitted people (population_file) over the draws, in turn
        params.update(cfg.people[(number - 1) % len(cfg.people)])
    seed = int(ss.generate_state(1)[0] % 2**31)
    return Participant(number, all_orders[(number - 1) % len(all_orders)], params, seed)


def participants(cfg: StudyConfig) -> list[Participant]:
    return [participant(cfg, i) for i in range(1, cfg.participants + 1)]


def session_length_s(cfg: StudyConfig, condition: str) -> float:
    s = cfg.session
    return s.failure_s + s.after_failure_cap_s if condition in FAILURE_CONDITIONS else s.duration_s


def session_scenario(
    cfg: StudyConfig, participant: Participant, condition: str, base: Scenario | None = None
) -> Scenario:
    """The base scenario (``cfg.base_scenario()`` unless given) with this session's condition,
    clock, failure and participant."""
    base = (cfg.base_scenario() if base is None else base).model_dump()
    fails = condition in FAILURE_CONDITIONS
    length = session_length_s(cfg, condition)
    dt = base["time"]["dt_s"]
    steps = math.ceil(round(length / dt, 6))
    base["time"]["duration_s"] = round(steps * dt, 9)
    base["ego"]["driver"] = "human"
    base["ego"]["condition"] = condition
    base["ego"]["failure"].update(
        kind="gap_1000m" if fails else "none",
        time_s=cfg.session.failure_s,
        end_after_control_s=cfg.session.end_after_control_s,
    )
    base["seed"] = participant.seed
    for key, value in participant.parameters.items():
        try:
            set_dotted(base, key, value, must_exist=True)
        except ConfigError:
            raise ConfigError(f"invalid config: population.{key}: not a scenario field") from None
    try:
        return build(Scenario, base)
    except ConfigError as e:
        raise ConfigError(
            f"{e} (in {participant.label}'s {condition} session: check population and scenario)"
        ) from None


def person_scenario(cfg: StudyConfig, participant: Participant, condition: str) -> Scenario:
    """A live participant's session (``phantomjam drive``): the study's session with the pedals
    measured from a person instead of driven by the virtual participant."""
    return with_updates(
        session_scenario(cfg, participant, condition), **{"ego.pedal_source": "measured"}
    )


def plan(cfg: StudyConfig) -> list[SessionPlan]:
    """Every session of the study, participant by participant, in each one's order."""
    out, base = [], cfg.base_scenario()
    for p in participants(cfg):
        for pos, cond in enumerate(p.order, start=1):
            out.append(SessionPlan(p, cond, pos, session_scenario(cfg, p, cond, base)))
    return out


def session_table(plans: list[SessionPlan]) -> pd.DataFrame:
    """The protocol as a table (a study folder's sessions.csv): participant, condition, order
    position, run folder, seed and the participant's drawn parameters."""
    rows = []
    for p in plans:
        row = {"participant": p.participant.number, "condition": p.condition,
               "position": p.position, "run": p.name, "seed": p.participant.seed}  # fmt: skip
        rows.append({**row, **p.participant.parameters})
    import pandas as pd

    return pd.DataFrame(rows)


def is_balanced(cfg: StudyConfig) -> bool:
    """Whether every order is driven by the same number of participants."""
    return cfg.order == "fixed" or cfg.participants % len(orders(cfg)) == 0


def order_description(cfg: StudyConfig) -> str:
    """How the orders are assigned, in words (never "balanced" when they are not)."""
    if cfg.order == "fixed":
        return "fixed order"
    k = len(orders(cfg))
    if is_balanced(cfg):
        return f"balanced orders ({k} orders × {cfg.participants // k})"
    base, extra = divmod(cfg.participants, k)
    return (
        f"unbalanced orders: {cfg.participants} participants over {k} orders, the first "
        f"{extra} driven by {base + 1}, the other {k - extra} by {base}"
    )
