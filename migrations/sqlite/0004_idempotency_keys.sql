-- Idempotency keys (the IETF httpapi `Idempotency-Key` header) of `POST /v1/clouds` and
-- `POST /v1/jobs`, per owner: the first request with a key claims it (`in_progress`); its
-- answer is recorded with the request's fingerprint (`done`) and replayed to every retry with
-- the same key and fingerprint for 24 hours. See src/service/idempotency.rs.
CREATE TABLE idempotency_keys (
    owner        TEXT NOT NULL,
    key          TEXT NOT NULL,
    endpoint     TEXT NOT NULL,              -- 'POST /v1/clouds' or 'POST /v1/jobs'
    state        TEXT NOT NULL CHECK (state IN ('in_progress', 'done')),
    -- A fresh id per claim: only the request holding the key may record or release it.
    holder       TEXT NOT NULL,
    -- The server process (a fresh id per start) that holds an in-progress key: one from an
    -- earlier start was cut off by a crash and is taken over by the next request.
    process      TEXT NOT NULL,
    created_at   INTEGER NOT NULL,           -- unix seconds of the claim
    fingerprint  TEXT,                       -- hex SHA-256 of the request (done)
    status       INTEGER,                    -- the recorded answer (done)
    headers      TEXT,                       -- JSON [[name, value], …]
    body         BLOB,
    PRIMARY KEY (owner, key)
);
CREATE INDEX idempotency_keys_created ON idempotency_keys (created_at);
