-- Access control: every cloud and job belongs to an owner, the hex prefix of the SHA-256 of
-- the API key that created it, or 'anonymous' when the service runs without keys (and for
-- everything created before this migration).
--
-- Clouds stay content-addressed, but per owner: two owners uploading the same bytes each get
-- their own cloud row (their own id) sharing one blob, data/clouds/<sha256>. SQLite cannot
-- drop the old UNIQUE (sha256) in place, so the table is rebuilt; nothing references it by
-- foreign key (jobs.cloud_id is checked by the service).
CREATE TABLE clouds_by_owner (
    id          TEXT PRIMARY KEY,
    owner       TEXT NOT NULL DEFAULT 'anonymous',
    sha256      TEXT NOT NULL,
    format      TEXT NOT NULL,
    points      INTEGER NOT NULL,
    bbox        TEXT NOT NULL,
    bytes       INTEGER NOT NULL,
    created_at  TEXT NOT NULL,
    UNIQUE (owner, sha256)
);
INSERT INTO clouds_by_owner (id, owner, sha256, format, points, bbox, bytes, created_at)
    SELECT id, 'anonymous', sha256, format, points, bbox, bytes, created_at FROM clouds;
DROP TABLE clouds;
ALTER TABLE clouds_by_owner RENAME TO clouds;
-- Is a blob still used by another owner's cloud?
CREATE INDEX clouds_sha256 ON clouds (sha256);

ALTER TABLE jobs ADD COLUMN owner TEXT NOT NULL DEFAULT 'anonymous';
CREATE INDEX jobs_owner_seq ON jobs (owner, seq);
