-- What the HTTP service reads: an event log of job state changes and finished steps (read by
-- id, so a client that reconnects asks for what came after the last id it saw), each worker's
-- last heartbeat, and the indexes that keep every page and API call independent of the size
-- of the whole database.

CREATE TABLE events (
    id {id},
    job_id BIGINT NOT NULL REFERENCES jobs(id),
    experiment_id BIGINT NOT NULL REFERENCES experiments(id),
    kind TEXT NOT NULL CHECK (kind IN ('state', 'step')),
    state TEXT NOT NULL,             -- the job's state once the event's transaction committed
    step BIGINT,                     -- the finished step (kind = 'step')
    at DOUBLE PRECISION NOT NULL
);

CREATE INDEX events_by_experiment ON events (experiment_id, id);
CREATE INDEX events_by_job ON events (job_id, id);

ALTER TABLE jobs ADD COLUMN heartbeat_at DOUBLE PRECISION;

CREATE INDEX jobs_by_experiment ON jobs (experiment_id, state, id);
CREATE INDEX jobs_by_state ON jobs (state, id);
CREATE INDEX jobs_by_lease ON jobs (lease_owner);
CREATE INDEX attempts_by_job ON attempts (job_id, id);
CREATE INDEX detectors_by_job ON detectors (job_id, step);
CREATE INDEX experiments_by_name ON experiments (name, id);
