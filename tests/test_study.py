"""The study: protocol, config errors, and a small study end to end (runs, tables, report)."""

from __future__ import annotations

import collections
import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from phantomjam.cli import app
from phantomjam.config import ConfigError
from phantomjam.recording import RecordingError
from phantomjam.study import analyse, load_study_config
from phantomjam.study.findings import seed_findings
from phantomjam.study.protocol import order_description, participants, plan


def test_balanced_orders_for_24_participants():
    ps = participants(load_study_config())
    counts = collections.Counter(p.order for p in ps)
    assert len(counts) == 6 and set(counts.values()) == {4}  # all 6 orders, 4 each
    assert all(sorted(p.order) == sorted(("manual", "haptic", "automated")) for p in ps)


def test_other_counts_fill_the_first_orders():
    cfg = load_study_config(participants=8, allow_unbalanced=True)
    counts = collections.Counter(p.order for p in participants(cfg))
    assert sorted(counts.values()) == [1, 1, 1, 1, 2, 2]
    assert order_description(cfg).startswith("unbalanced orders: 8 participants over 6 orders")


def test_participants_are_the_same_people_whatever_n_and_condition():
    few = participants(load_study_config(participants=3, allow_unbalanced=True))
    many = participants(load_study_config(participants=24))
    assert [p.parameters for p in few] == [p.parameters for p in many[:3]]
    assert few[0].parameters != few[1].parameters
    cfg = load_study_config(participants=2, allow_unbalanced=True)
    sessions = [s for s in plan(cfg) if s.participant.number == 1]
    humans = {s.scenario.ego.human for s in sessions}
    assert len(humans) == 1 and len({s.scenario.seed for s in sessions}) == 1  # paired design
    by = {s.condition: s.scenario for s in sessions}
    assert by["manual"].ego.failure.kind == "none" and by["manual"].time.duration_s == 480
    assert by["haptic"].ego.failure.time_s == 480 and by["automated"].time.duration_s == 540
    assert {s.position for s in sessions} == {1, 2, 3}


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("participants=0", "participants: Input should be greater than or equal to 1"),
        ("conditions=['manual','manual']", "repeat a condition"),
        ("population.'ego.human.nope'={dist='fixed',value=1}", "population.ego.human.nope"),
        ("population.'ego.human.reaction_time_s'={dist='uniform',low=2,high=1}", "must not exceed"),
        ("scenario.ring.vehicles=0", "scenario.ring.vehicles"),
        ("session.duration_s=-1", "allowed: 0 < session.duration_s ≤ 7200"),
    ],
)
def test_bad_study_config_names_the_field(override, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        cfg = load_study_config(overrides=[override])
        plan(cfg)


def test_every_bad_scenario_field_is_named_under_scenario():
    # two errors in the [scenario] table: each is named with its full dotted key
    with pytest.raises(ConfigError) as e:
        load_study_config(overrides=["scenario.ring.vehicles=0", "scenario.ring.length_m=-1"])
    assert "scenario.ring.vehicles" in str(e.value) and "scenario.ring.length_m" in str(e.value)
    assert "; ring." not in str(e.value)


def test_seed_findings_ship_with_their_sources():
    f = seed_findings()
    assert len(f["comparisons"]) == 25 and all(c["source"] for c in f["comparisons"])
    jam = [c for c in f["counts"] if c["metric"] == "jam_unsolved"]
    assert [c["count"] for c in jam] == [9, 2, 0]


def test_small_study_writes_every_table(small_study):
    d = small_study.directory
    m = pd.read_csv(d / "metrics.csv")
    assert len(m) == 6 and set(m.condition) == {"manual", "haptic", "automated"}
    assert m.loc[m.condition == "manual", "min_gap_after_failure_m"].isna().all()
    assert sorted((d / "runs").iterdir())[0].name == "sub-01_cond-automated"
    s = pd.read_csv(d / "stats.csv")
    assert {"metric", "comparison", "test", "statistic", "p", "ci_low", "cohen_dz"} <= set(s)
    html = (d / "report.html").read_text(encoding="utf-8")
    assert html.count("data:image/png;base64,") >= 5 and "fill in no" in html
    assert "<h2>Participants</h2>" in html and "reaction time [s]" in html
    assert json.loads((d / "study.json").read_text())["config"]["participants"] == 2
    manual = pd.read_parquet(d / "runs" / "sub-01_cond-manual" / "ego.parquet")
    assert manual.time_s.iloc[-1] == pytest.approx(39.9)  # ended at its own length in the batch


def test_a_study_folders_study_json_loads_as_its_config(small_study):
    assert load_study_config(small_study.directory / "study.json") == small_study.config


def test_report_rebuilds_the_same_tables(small_study):
    d = small_study.directory
    before = {n: (d / n).read_text() for n in ("metrics.csv", "stats.csv", "findings.csv")}
    result = CliRunner().invoke(app, ["report", str(d)])
    assert result.exit_code == 0, result.output
    assert "the seed's findings beside this run's" in result.output
    assert {n: (d / n).read_text() for n in before} == before


def test_a_corrupted_run_is_named_and_the_report_is_kept(study_copy):
    d = study_copy
    report = (d / "report.html").read_bytes()
    (d / "runs" / "sub-02_cond-haptic" / "ego.parquet").write_bytes(b"not parquet")
    with pytest.raises(RecordingError, match=r"sub-02_cond-haptic/ego.parquet is corrupted"):
        analyse(d, echo=lambda *_: None)
    assert (d / "report.html").read_bytes() == report
    assert not [p for p in d.rglob("*.tmp")]
    result = CliRunner().invoke(app, ["report", str(d)])
    assert result.exit_code == 2 and "ego.parquet is corrupted" in result.output


def test_a_folder_without_study_json_is_refused(study_copy):
    d = study_copy
    (d / "study.json").unlink()  # as after a study that failed half way
    with pytest.raises(RecordingError, match="study.json is missing"):
        analyse(d, echo=lambda *_: None)


def test_acceptance_answers_join_the_report(study_copy, tmp_path):
    d = study_copy
    rows = [{"participant": p, "system": sys, **{f"item{i}": (p + i) % 5 - 2 for i in range(1, 10)}}
            for p in (1, 2) for sys in ("haptic", "automated")]  # fmt: skip
    pd.DataFrame(rows).to_csv(tmp_path / "vdl.csv", index=False)
    result = CliRunner().invoke(app, ["report", str(d), "--acceptance", str(tmp_path / "vdl.csv")])
    assert result.exit_code == 0, result.output
    s = pd.read_csv(d / "stats.csv")
    assert set(s[s.metric.str.startswith("vdl_")].metric) == {"vdl_usefulness", "vdl_satisfaction"}
    assert (d / "figures" / "acceptance.png").exists()
    assert "acceptance.png" in (d / "report.html").read_text(encoding="utf-8")
    # the study keeps its own copy: a later plain report still scores the answers
    assert (d / "acceptance.csv").read_bytes() == (tmp_path / "vdl.csv").read_bytes()
    (tmp_path / "vdl.csv").unlink()
    result = CliRunner().invoke(app, ["report", str(d)])
    assert result.exit_code == 0, result.output
    assert pd.read_csv(d / "stats.csv").equals(s)


def test_study_cli_rejects_a_bad_field():
    result = CliRunner().invoke(app, ["study", "--participants", "0"])
    assert result.exit_code == 2 and "participants" in result.output


def test_a_study_runs_in_chunks_of_one_compiled_program(monkeypatch):
    import jax

    from phantomjam import simulation
    from phantomjam.engine import structure_of
    from phantomjam.study import runner

    # chunks of CHUNK_SESSIONS = 36 (the bar moves per chunk), whole multiples of the devices:
    # 13 sessions on 2 devices fill one chunk of 14; on 16 devices 36 rounds up to 48
    monkeypatch.setattr(jax, "device_count", lambda: 2)
    assert [runner._chunk_size(n) for n in (72, 6, 13)] == [36, 6, 14]
    monkeypatch.setattr(jax, "device_count", lambda: 16)
    assert runner._chunk_size(72) == 48
    # every chunk is compiled for the whole study's structure: a chunk of short manual
    # sessions gets the failing sessions' length and the slowest reaction's buffer
    plans = plan(load_study_config(participants=6))
    manual = [p.scenario for p in plans if p.condition == "manual"][:2]
    everyone = [p.scenario for p in plans]
    alone, _, _ = simulation._prepare(manual)
    shared, _, _ = simulation._prepare(manual, structure_from=everyone)
    longest = max(structure_of(s).steps for s in everyone)
    assert alone.steps < shared.steps == longest
    assert shared.delay_slots == max(structure_of(s).delay_slots for s in everyone)
