"""A chunked sweep: the samples run in chunks of any size give the per-sample results of the
unchunked batch bit for bit (every operation of the loop acts on one sample's row), the
CSV streamed to disk is the table, and sweep.json keeps a bounded sample of records."""

from __future__ import annotations

import json

import numpy as np
import pytest

import flatdisc as fd
from flatdisc.errors import ConfigError
from flatdisc.studies import monte_carlo
from flatdisc.studies.monte_carlo import run_study, study_summary, study_table, write_study

COUNT = 23  # radius 1 around the seed example's initial state: some samples leave the chart


@pytest.fixture(scope="module")
def studies(seed_problem):
    run = {
        c: run_study(seed_problem, samples=COUNT, seed=3, radius=1.0, chunk_size=c, progress=False)
        for c in (1, 7, COUNT)
    }
    return run


def test_csv_rows_do_not_depend_on_the_chunk_size(studies):
    rows = {c: study_table(s).splitlines() for c, s in studies.items()}
    assert len(rows[COUNT]) == COUNT + 1
    assert rows[1] == rows[COUNT]
    assert rows[7] == rows[COUNT]
    counts = studies[COUNT].result.counts()
    assert counts["chart_exit"] > 0 and counts["complete"] > 0  # both kinds of row are compared


def test_recorded_samples_and_accuracy_do_not_depend_on_the_chunk_size(studies):
    full = studies[COUNT]
    for c in (1, 7):
        s = studies[c]
        assert sorted(s.result.signals) == sorted(full.result.signals) == [0, 1]
        for i in (0, 1):
            assert np.array_equal(s.result.trajectories[i], full.result.trajectories[i])
        assert s.accuracy == full.accuracy
        assert sorted(s.result.errors) == sorted(full.result.errors)
        for i, e in full.result.errors.items():
            assert str(s.result.errors[i]) == str(e)


def test_streamed_csv_is_the_table_and_json_is_bounded(studies, tmp_path, monkeypatch):
    study = studies[7]
    monkeypatch.setattr(monte_carlo, "CSV_ROWS_PER_PIECE", 4)
    monkeypatch.setattr(monte_carlo, "PER_SAMPLE_JSON", 5)
    write_study(study, tmp_path)
    assert (tmp_path / "sweep.csv").read_text() == study_table(study)
    summ = json.loads((tmp_path / "sweep.json").read_text())
    assert [p["index"] for p in summ["per_sample"]] == list(range(5))
    assert summ["per_sample_shown"] == {"records": 5, "of": COUNT, "all_samples_in": "sweep.csv"}
    assert summ["counts"] == study.result.counts()  # the statistics still cover every sample
    assert sum(summ["counts"].values()) == COUNT
    monkeypatch.setattr(monte_carlo, "PER_SAMPLE_JSON", 1000)
    assert len(study_summary(study)["per_sample"]) == COUNT


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_chunk_size_must_be_a_positive_integer(seed_problem, bad):
    with pytest.raises(ConfigError, match="chunk_size"):
        fd.sweep(seed_problem, samples=4, chunk_size=bad, progress=False)
