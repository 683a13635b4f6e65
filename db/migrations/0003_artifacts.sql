-- Objects in the artifact store that rows name (an action's `recording` is one's key). Keys are
-- content-addressed (KIND/ab/SHA256.EXT); the object is put before the transaction that
-- inserts its row and names it commits, so the database never names a missing object. Rows
-- written before this table existed name a file on the worker's disk instead, with no row here.

CREATE TABLE artifacts (
    key TEXT PRIMARY KEY,
    sha256 TEXT NOT NULL,            -- of the object's bytes, lowercase hex
    bytes BIGINT NOT NULL,
    media_type TEXT NOT NULL
);

-- (attempts.outcome may now also be 'released': the worker was stopping and handed the job back.)

-- A report's charts (the newest of each name), by key.
CREATE TABLE experiment_artifacts (
    experiment_id BIGINT NOT NULL REFERENCES experiments(id),
    name TEXT NOT NULL,              -- validation_mcc.png, fitness.png
    key TEXT NOT NULL REFERENCES artifacts(key),
    PRIMARY KEY (experiment_id, name)
);
