-- The service's schema on PostgreSQL (cluster mode, issue 11): the same tables, columns,
-- constraints and indexes as migrations/sqlite/ after 0006_owner_turns.sql, where each
-- column's meaning is described. Integers are BIGINT (SQLite's INTEGER is 64-bit), times
-- are the same RFC 3339 text or unix seconds / milliseconds as there, and the recorded
-- answer's body is BYTEA. Text that is listed in order sorts by bytes (COLLATE "C"), as in
-- SQLite, whatever the cluster's locale. A schema change is a new file here and in
-- migrations/sqlite/.

-- Clouds: content-addressed per owner; two owners' identical uploads share one blob.
CREATE TABLE clouds (
    id          TEXT PRIMARY KEY,
    owner       TEXT NOT NULL DEFAULT 'anonymous',
    sha256      TEXT NOT NULL,
    format      TEXT NOT NULL,
    points      BIGINT NOT NULL,
    bbox        TEXT NOT NULL,           -- JSON {"min": [x, y, z], "max": [x, y, z]}
    bytes       BIGINT NOT NULL,
    created_at  TEXT NOT NULL,
    source      TEXT NOT NULL DEFAULT 'points' CHECK (source IN ('points', 'mesh')),
    mesh        TEXT,                    -- for a mesh: faces, vertices, area, sampling, JSON
    UNIQUE (owner, sha256)
);
CREATE INDEX clouds_sha256 ON clouds (sha256);

-- Jobs: `seq` orders them (newest first in listings, cursor pagination); `version` changes
-- on every update and is the ETag.
CREATE TABLE jobs (
    id                 TEXT PRIMARY KEY,
    seq                BIGINT NOT NULL UNIQUE,
    cloud_id           TEXT NOT NULL,
    init_job_id        TEXT,
    request            TEXT NOT NULL,    -- the submitted parameters, JSON
    params             TEXT NOT NULL,    -- the resolved engine parameters, JSON
    state              TEXT NOT NULL CHECK (state IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    cancel_requested   BIGINT NOT NULL DEFAULT 0,
    progress           TEXT,             -- latest progress, JSON
    error              TEXT,             -- problem details, JSON
    result             TEXT,             -- result summary, JSON
    attempts           BIGINT NOT NULL DEFAULT 0,
    resumed_from_epoch BIGINT,
    created_at         TEXT NOT NULL,
    started_at         TEXT,
    finished_at        TEXT,
    version            BIGINT NOT NULL DEFAULT 0,
    owner              TEXT NOT NULL DEFAULT 'anonymous',
    callback_url       TEXT
);
CREATE INDEX jobs_state_seq ON jobs (state, seq);
CREATE INDEX jobs_owner_seq ON jobs (owner, seq);
CREATE INDEX jobs_owner_state ON jobs (owner, state);

-- Every event a job emitted (Last-Event-ID resumption, across restarts too).
CREATE TABLE job_events (
    job_id  TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    seq     BIGINT NOT NULL,
    kind    TEXT NOT NULL,
    data    TEXT NOT NULL,
    PRIMARY KEY (job_id, seq)
);

-- Artifacts of jobs; a row exists only once its file is complete.
CREATE TABLE artifacts (
    job_id        TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    name          TEXT COLLATE "C" NOT NULL,  -- listed in byte order, as SQLite does
    path          TEXT NOT NULL,
    sha256        TEXT NOT NULL,
    bytes         BIGINT NOT NULL,
    content_type  TEXT NOT NULL,
    PRIMARY KEY (job_id, name)
);

-- Idempotency keys of POST /v1/clouds and POST /v1/jobs, per owner.
CREATE TABLE idempotency_keys (
    owner        TEXT NOT NULL,
    key          TEXT NOT NULL,
    endpoint     TEXT NOT NULL,          -- 'POST /v1/clouds' or 'POST /v1/jobs'
    state        TEXT NOT NULL CHECK (state IN ('in_progress', 'done')),
    holder       TEXT NOT NULL,          -- a fresh id per claim
    process      TEXT NOT NULL,          -- the server process holding an in-progress key
    created_at   BIGINT NOT NULL,        -- unix seconds of the claim
    fingerprint  TEXT,                   -- hex SHA-256 of the request (done)
    status       BIGINT,                 -- the recorded answer (done)
    headers      TEXT,                   -- JSON [[name, value], …]
    body         BYTEA,
    PRIMARY KEY (owner, key)
);
CREATE INDEX idempotency_keys_created ON idempotency_keys (created_at);

-- Webhooks: a finished job's delivery, written in the transaction that records the end.
CREATE TABLE webhook_deliveries (
    id               TEXT COLLATE "C" PRIMARY KEY,  -- the `webhook-id` header, the same on every retry
    job_id           TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    owner            TEXT NOT NULL,      -- whose secret signs it
    url              TEXT NOT NULL,
    event            TEXT NOT NULL,      -- 'job.succeeded', 'job.failed' or 'job.cancelled'
    body             TEXT NOT NULL,      -- the job JSON, sent byte for byte on every attempt
    state            TEXT NOT NULL CHECK (state IN ('pending', 'delivered', 'failed')),
    created_at       BIGINT NOT NULL,    -- unix milliseconds; retries stop 24 h after it
    next_attempt_at  BIGINT,             -- unix milliseconds; NULL once delivered or failed
    lease_until      BIGINT,             -- while an attempt is in flight
    attempts         BIGINT NOT NULL DEFAULT 0,
    finished_at      BIGINT              -- unix milliseconds of delivery or giving up
);
CREATE INDEX webhook_deliveries_due ON webhook_deliveries (state, next_attempt_at);
CREATE INDEX webhook_deliveries_job ON webhook_deliveries (job_id);

CREATE TABLE webhook_attempts (
    delivery_id  TEXT NOT NULL REFERENCES webhook_deliveries (id) ON DELETE CASCADE,
    n            BIGINT NOT NULL,        -- 1, 2, …
    started_at   BIGINT NOT NULL,        -- unix milliseconds
    duration_ms  BIGINT NOT NULL,
    status_code  BIGINT,                 -- NULL when no answer came
    error        TEXT,
    PRIMARY KEY (delivery_id, n)
);

-- Fair scheduling: each owner's last turn at the workers (see Db::claim_next).
CREATE TABLE owner_turns (
    owner       TEXT PRIMARY KEY,
    last_claim  BIGINT NOT NULL          -- 1, 2, …: the order of claims over all owners
);
