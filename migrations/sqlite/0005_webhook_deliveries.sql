-- Webhooks: a job created with a `callback_url` keeps it here; when the job reaches a
-- terminal state, the same transaction that records that state stores a delivery (the job
-- as `GET /v1/jobs/{id}` shows it then, as the exact body to send), so a crash after the
-- terminal state still delivers after the restart. The delivery loop attempts due rows,
-- records every attempt and reschedules with exponential backoff. See
-- src/service/webhooks/.
ALTER TABLE jobs ADD COLUMN callback_url TEXT;

CREATE TABLE webhook_deliveries (
    id               TEXT PRIMARY KEY,      -- the `webhook-id` header, the same on every retry
    job_id           TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    owner            TEXT NOT NULL,         -- whose secret signs it
    url              TEXT NOT NULL,
    event            TEXT NOT NULL,         -- 'job.succeeded', 'job.failed' or 'job.cancelled'
    body             TEXT NOT NULL,         -- the job JSON, sent byte for byte on every attempt
    state            TEXT NOT NULL CHECK (state IN ('pending', 'delivered', 'failed')),
    created_at       INTEGER NOT NULL,      -- unix milliseconds; retries stop 24 h after it
    next_attempt_at  INTEGER,               -- unix milliseconds; NULL once delivered or failed
    -- While an attempt is in flight: until when it holds the row (an attempt cut off by a
    -- crash is retried after it).
    lease_until      INTEGER,
    attempts         INTEGER NOT NULL DEFAULT 0,
    finished_at      INTEGER                -- unix milliseconds of delivery or giving up
);
CREATE INDEX webhook_deliveries_due ON webhook_deliveries (state, next_attempt_at);
CREATE INDEX webhook_deliveries_job ON webhook_deliveries (job_id);

-- One row per attempt: when, how long, the receiver's status or why there was none.
CREATE TABLE webhook_attempts (
    delivery_id  TEXT NOT NULL REFERENCES webhook_deliveries (id) ON DELETE CASCADE,
    n            INTEGER NOT NULL,          -- 1, 2, …
    started_at   INTEGER NOT NULL,          -- unix milliseconds
    duration_ms  INTEGER NOT NULL,
    status_code  INTEGER,                   -- NULL when no answer came
    error        TEXT,                      -- time-out, refused address, connection error
    PRIMARY KEY (delivery_id, n)
);
