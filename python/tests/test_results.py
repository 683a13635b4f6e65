"""evovis.Results reads what a CLI run wrote (the same rows as `evovis query`), and its
submit, status and cancel act on the same queue the CLI sees."""

import json

import evovis
import numpy as np
import pytest

SPEC = """
# One lean after the static baseline, little evolution: seconds of work.
name = "python_reads"
scene = "sided_block"
actions = ["lean_left"]
labels = "oracle"
strategy = "round_robin"
budget = 1
seed = 2

[evolution]
baseline_generations = 20
generations_per_action = 10
"""


@pytest.fixture(scope="module")
def ran(tmp_path_factory, run_cli):
    """A results database an `evovis run` wrote."""
    folder = tmp_path_factory.mktemp("results")
    spec = folder / "spec.toml"
    spec.write_text(SPEC)
    db = folder / "evovis.db"
    run_cli(
        "run", spec, "--db", db, "--store", folder / "runs", "--report", folder / "report"
    )
    return db


def test_queries_read_the_rows_the_cli_reads(ran, run_cli):
    results = evovis.Results(str(ran))
    sql = "SELECT * FROM job_results"
    rows = results.query(sql)
    from_cli = json.loads(run_cli("query", sql, "--format", "json", "--db", ran).stdout)
    assert rows == from_cli
    assert len(rows) == 1 and rows[0]["state"] == "succeeded" and rows[0]["actions_taken"] == 1
    assert 0.0 <= rows[0]["final_mcc"] <= 1.0
    columns = results.columns(
        "SELECT step, value, target FROM metrics WHERE name = 'mcc' ORDER BY step"
    )
    assert columns["step"].dtype == np.int64 and columns["value"].dtype == np.float64
    assert columns["target"].dtype == object and len(columns["step"]) == len(columns["value"]) >= 2
    with pytest.raises(evovis.EvovisError):
        results.query("DELETE FROM jobs")
    assert len(results.query("SELECT id FROM jobs")) == 1, "nothing was deleted"


def test_a_query_past_its_time_limit_is_ended_and_the_next_one_answers(ran):
    results = evovis.Results(str(ran))
    endless = "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) SELECT count(*) FROM c"
    with pytest.raises(evovis.EvovisError, match="the database ended it"):
        results.query(endless, time_limit=0.5)
    with pytest.raises(evovis.EvovisError, match="the database ended it"):
        results.columns(endless, time_limit=0.5)
    with pytest.raises(ValueError, match="time_limit=-1"):
        results.query("SELECT 1", time_limit=-1)
    assert results.query("SELECT 1 AS one", time_limit=None) == [{"one": 1}]


def test_status_is_the_cli_s(ran, run_cli):
    results = evovis.Results(str(ran))
    (job,) = results.status()
    assert job["state"] == "succeeded" and job["label"] and job["step"] == 1
    one = results.status(job["id"])
    assert [a["step"] for a in one["actions"]] == [0, 1]
    assert one["actions"][1]["action"] == "lean_left"
    text = run_cli("status", job["id"], "--db", ran).stdout
    for action in one["actions"]:
        assert action["action"] in text
    detector_id = results.query("SELECT id FROM detectors ORDER BY id DESC LIMIT 1")[0]["id"]
    detector = results.detector(detector_id)
    assert detector.active_steps >= 0
    assert detector.detect(np.zeros((48, 64, 3), np.uint8)).shape == (48, 64)


def test_submit_and_cancel_act_on_the_queue_the_cli_sees(tmp_path, run_cli):
    db = str(tmp_path / "queue.db")
    results = evovis.Results(db, create=True)
    submitted = results.submit(SPEC, sweep=["seed=1,2"])
    assert len(submitted["jobs"]) == 2
    listed = json.loads(run_cli("query", "SELECT id, state FROM jobs", "--format", "json", "--db", db).stdout)
    assert [r["id"] for r in listed] == submitted["jobs"]
    assert {r["state"] for r in listed} == {"queued"}
    assert results.cancel(submitted["jobs"][0]) == "queued"
    assert results.cancel(submitted["jobs"][0]).startswith("already ")
    assert "cancelled" in run_cli("status", "--db", db).stdout
    # A spec file by path, and a bad spec refused by name with nothing queued.
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    assert len(results.submit(spec)["jobs"]) == 1
    with pytest.raises(evovis.EvovisError, match="the spec"):
        results.submit(SPEC.replace('budget = 1', 'budget = "one"'))
    assert len(results.status()) == 3
