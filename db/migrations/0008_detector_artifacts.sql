-- A detector's exports (its Rust source, by file name), put in the artifact store by
-- `evovis export --store`; the newest of each name replaces the one before.
CREATE TABLE detector_artifacts (
    detector_id BIGINT NOT NULL REFERENCES detectors(id),
    name TEXT NOT NULL,              -- the exported file's name, e.g. detect.rs
    key TEXT NOT NULL REFERENCES artifacts(key),
    PRIMARY KEY (detector_id, name)
);
