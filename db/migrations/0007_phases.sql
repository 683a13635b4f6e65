-- A job's profile: how long each phase of each step took (seconds of wall time), written after the
-- step's results. The phases are `setup` (before the first step an attempt runs: the scene, the
-- validation views, the simulator, the replay of what was done; kept with that step), `act`
-- (simulate and render the action, store its frames), `tries` (the ceiling's tries of every
-- action), `labels` (the training labels of every frame so far), `evolve` (retraining each target),
-- `score` (scoring the detectors on the training, held-out and validation frames, exporting them),
-- `measure` (the detectors' uncertainty on the latest views) and `write` (the step's results into
-- the database). `secs` of a step's phases add up to its time but for the profile's own write.

CREATE TABLE phases (
    job_id BIGINT NOT NULL REFERENCES jobs(id),
    step BIGINT NOT NULL,
    phase TEXT NOT NULL,
    secs DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (job_id, step, phase)
);
