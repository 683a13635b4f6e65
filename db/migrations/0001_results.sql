-- The results database. One text for SQLite and PostgreSQL: `{id}` becomes the backend's
-- auto-numbered key and `{blob}` its byte-string type; every other type is spelt so that both
-- read it alike (BIGINT is i64, DOUBLE PRECISION is f64). Times are Unix seconds.

CREATE TABLE experiments (
    id {id},
    name TEXT NOT NULL,
    spec TEXT NOT NULL,              -- the spec file as submitted (TOML)
    created_at DOUBLE PRECISION NOT NULL
);

-- One job is one run of the interaction loop: a scene, a strategy, a label source, a seed.
CREATE TABLE jobs (
    id {id},
    experiment_id BIGINT NOT NULL REFERENCES experiments(id),
    label TEXT NOT NULL,             -- what the sweep varied, e.g. "strategy=ucb seed=2"
    scene TEXT NOT NULL,
    strategy TEXT NOT NULL,
    label_source TEXT NOT NULL,
    seed BIGINT NOT NULL,
    spec TEXT NOT NULL,              -- the job's own spec (JSON), sweep applied
    priority BIGINT NOT NULL,
    state TEXT NOT NULL CHECK (state IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    attempts BIGINT NOT NULL DEFAULT 0,
    max_attempts BIGINT NOT NULL,
    not_before DOUBLE PRECISION NOT NULL, -- retry backoff: not claimed before this time
    epoch BIGINT NOT NULL DEFAULT 0,      -- raised by every claim; fences the lease holder's writes
    lease_owner TEXT,
    lease_expires DOUBLE PRECISION,
    progress TEXT,                   -- the loop's resume point (JSON), written with each step
    error TEXT,
    created_at DOUBLE PRECISION NOT NULL,
    finished_at DOUBLE PRECISION
);
CREATE INDEX jobs_claimable ON jobs (state, priority, id);

CREATE TABLE attempts (
    id {id},
    job_id BIGINT NOT NULL REFERENCES jobs(id),
    epoch BIGINT NOT NULL,
    worker TEXT NOT NULL,
    started_at DOUBLE PRECISION NOT NULL,
    ended_at DOUBLE PRECISION,
    outcome TEXT,                    -- succeeded, failed, retry, lost (lease taken over), cancelled
    error TEXT,
    UNIQUE (job_id, epoch)
);

-- Every action the robot performed; step 0 is the static baseline.
CREATE TABLE actions (
    job_id BIGINT NOT NULL REFERENCES jobs(id),
    step BIGINT NOT NULL,
    attempt_id BIGINT NOT NULL REFERENCES attempts(id),
    name TEXT NOT NULL,
    kind TEXT NOT NULL,
    parameters TEXT NOT NULL,        -- the repertoire entry (JSON)
    succeeded BIGINT NOT NULL,       -- 0 or 1
    detail TEXT NOT NULL,
    target_moved DOUBLE PRECISION NOT NULL,
    frames BIGINT NOT NULL,
    recording TEXT,                  -- the step's MCAP file
    PRIMARY KEY (job_id, step)
);

-- The frames each action yielded, with their labels: the collected data a resumed job starts from.
CREATE TABLE frames (
    job_id BIGINT NOT NULL REFERENCES jobs(id),
    step BIGINT NOT NULL,
    name TEXT NOT NULL,
    image {blob} NOT NULL,           -- PNG, BGR
    labels {blob} NOT NULL,          -- PNG, one grey level per object (0 nothing)
    info TEXT NOT NULL,              -- camera pose, object poses, time (JSON)
    PRIMARY KEY (job_id, step, name)
);

-- The evolver's latest checkpoint per target within the step in progress.
CREATE TABLE checkpoints (
    job_id BIGINT NOT NULL REFERENCES jobs(id),
    target TEXT NOT NULL,
    step BIGINT NOT NULL,
    generation BIGINT NOT NULL,
    checkpoint TEXT NOT NULL,
    PRIMARY KEY (job_id, target)
);

-- The best detector per target after each step.
CREATE TABLE detectors (
    id {id},
    job_id BIGINT NOT NULL REFERENCES jobs(id),
    attempt_id BIGINT NOT NULL REFERENCES attempts(id),
    target TEXT NOT NULL,
    step BIGINT NOT NULL,
    genome_hash TEXT NOT NULL,
    genome TEXT NOT NULL,            -- the detector file (JSON): genome, settings, seed, scores
    rust TEXT NOT NULL,              -- the same detector exported as Rust
    UNIQUE (job_id, target, step)
);

CREATE TABLE fitness (
    job_id BIGINT NOT NULL REFERENCES jobs(id),
    target TEXT NOT NULL,
    step BIGINT NOT NULL,
    generation BIGINT NOT NULL,      -- counted from the start of the job
    fitness DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (job_id, target, step, generation)
);

-- One score of one detector on one evaluation set after one step. The key leaves out the
-- attempt, so a step redone after a takeover cannot write a second row.
CREATE TABLE metrics (
    job_id BIGINT NOT NULL REFERENCES jobs(id),
    target TEXT NOT NULL,
    eval_set TEXT NOT NULL,          -- train or validation
    step BIGINT NOT NULL,
    name TEXT NOT NULL,              -- mcc, f1, iou, precision, recall
    value DOUBLE PRECISION NOT NULL,
    attempt_id BIGINT NOT NULL REFERENCES attempts(id),
    PRIMARY KEY (job_id, target, eval_set, step, name)
);

-- One row per job: validation MCC (mean over targets) at the baseline and after the last step.
CREATE VIEW job_results AS
SELECT j.id AS job_id, j.experiment_id, j.label, j.scene, j.strategy, j.label_source, j.seed,
       j.state,
       (SELECT AVG(m.value) FROM metrics m WHERE m.job_id = j.id AND m.eval_set = 'validation'
          AND m.name = 'mcc' AND m.step = 0) AS baseline_mcc,
       (SELECT AVG(m.value) FROM metrics m WHERE m.job_id = j.id AND m.eval_set = 'validation'
          AND m.name = 'mcc' AND m.step = (SELECT MAX(step) FROM metrics WHERE job_id = j.id))
          AS final_mcc,
       (SELECT MAX(step) FROM actions a WHERE a.job_id = j.id) AS actions_taken
FROM jobs j;

-- One row per action performed and target: validation MCC before and after it.
CREATE VIEW action_gains AS
SELECT a.job_id, j.experiment_id, j.strategy, j.seed, a.step, a.name AS action, a.succeeded,
       after.target, before.value AS mcc_before, after.value AS mcc_after,
       after.value - before.value AS improvement
FROM actions a
JOIN jobs j ON j.id = a.job_id
JOIN metrics after ON after.job_id = a.job_id AND after.step = a.step
     AND after.eval_set = 'validation' AND after.name = 'mcc'
JOIN metrics before ON before.job_id = a.job_id AND before.step = a.step - 1
     AND before.target = after.target AND before.eval_set = 'validation' AND before.name = 'mcc'
WHERE a.step > 0;
