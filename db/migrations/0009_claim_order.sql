-- A claim takes the most urgent claimable job: priority first (highest), then the oldest id.
-- With this index each of its two halves (queued; running with an expired lease) reads one
-- entry instead of sorting every claimable job, so a claim costs the same with ten jobs queued
-- or ten thousand.
CREATE INDEX jobs_claim_order ON jobs (state, priority DESC, id);
