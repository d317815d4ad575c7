-- Clouds: uploaded once, content-addressed by the SHA-256 of their bytes.
CREATE TABLE clouds (
    id          TEXT PRIMARY KEY,
    sha256      TEXT NOT NULL UNIQUE,
    format      TEXT NOT NULL,
    points      INTEGER NOT NULL,
    bbox        TEXT NOT NULL,           -- JSON {"min": [x, y, z], "max": [x, y, z]}
    bytes       INTEGER NOT NULL,
    created_at  TEXT NOT NULL
);

-- Jobs: parameters, state machine, progress, result. `seq` orders them (newest first in
-- listings, cursor pagination); `version` changes on every update and is the ETag.
CREATE TABLE jobs (
    id                TEXT PRIMARY KEY,
    seq               INTEGER NOT NULL UNIQUE,
    cloud_id          TEXT NOT NULL,
    init_job_id       TEXT,
    request           TEXT NOT NULL,     -- the submitted parameters, JSON
    params            TEXT NOT NULL,     -- the resolved engine parameters, JSON
    state             TEXT NOT NULL CHECK (state IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    cancel_requested  INTEGER NOT NULL DEFAULT 0,
    progress          TEXT,              -- latest progress, JSON
    error             TEXT,              -- problem details, JSON
    result            TEXT,              -- result summary, JSON
    attempts          INTEGER NOT NULL DEFAULT 0,
    resumed_from_epoch INTEGER,
    created_at        TEXT NOT NULL,
    started_at        TEXT,
    finished_at       TEXT,
    version           INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX jobs_state_seq ON jobs (state, seq);

-- Every event a job emitted, so that a client reconnecting with Last-Event-ID gets exactly
-- what it missed, across server restarts too.
CREATE TABLE job_events (
    job_id  TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    seq     INTEGER NOT NULL,
    kind    TEXT NOT NULL,
    data    TEXT NOT NULL,
    PRIMARY KEY (job_id, seq)
);

-- Artifacts of finished jobs; a row exists only once its file is complete on disk.
CREATE TABLE artifacts (
    job_id        TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    name          TEXT NOT NULL,
    path          TEXT NOT NULL,
    sha256        TEXT NOT NULL,
    bytes         INTEGER NOT NULL,
    content_type  TEXT NOT NULL,
    PRIMARY KEY (job_id, name)
);
