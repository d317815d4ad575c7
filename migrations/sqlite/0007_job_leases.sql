-- The job queue's leases (issue 11): a claim stamps the running attempt with the node that
-- holds it and until when (unix milliseconds, like webhook_deliveries.lease_until); the
-- holder's heartbeat moves the end forward. Every write of a running attempt is fenced by
-- state = 'running', its attempt number and lease_owner; a rescuer returns jobs whose lease
-- ended to the queue. Both are NULL while a job is not running. See Db::claim_next and
-- Db::rescue_expired.
ALTER TABLE jobs ADD COLUMN lease_owner TEXT;
ALTER TABLE jobs ADD COLUMN lease_expires_at INTEGER;

CREATE INDEX jobs_state_lease ON jobs (state, lease_expires_at);
