-- Fair scheduling (issue 13): workers take queued jobs round-robin across owners. The turn
-- is derived from this table, not from memory, so it survives a crash or restart: each claim
-- stamps its owner with the next value of one counter, and the next claim goes to the owner
-- with queued jobs whose last claim is oldest (an owner never served goes first), and within
-- that owner to its oldest queued job. See Db::claim_next in src/service/db.rs.
CREATE TABLE owner_turns (
    owner       TEXT PRIMARY KEY,
    last_claim  INTEGER NOT NULL           -- 1, 2, …: the order of claims over all owners
);

-- Per-owner limits count an owner's queued and running jobs.
CREATE INDEX jobs_owner_state ON jobs (owner, state);
