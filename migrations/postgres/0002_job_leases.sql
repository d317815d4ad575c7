-- The job queue's leases (issue 11), as migrations/sqlite/0007_job_leases.sql: the node id
-- holding a running attempt and the end of its lease (unix milliseconds), both NULL while
-- the job is not running.
ALTER TABLE jobs ADD COLUMN lease_owner TEXT;
ALTER TABLE jobs ADD COLUMN lease_expires_at BIGINT;

CREATE INDEX jobs_state_lease ON jobs (state, lease_expires_at);
