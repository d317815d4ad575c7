-- Mesh uploads: a file with faces is sampled uniformly over its area (SPEC §6). `source` says
-- which kind of upload a cloud came from; `mesh` holds, for a mesh, its face and vertex counts,
-- its area, the sampling (count and seed) and the SHA-256 of the file itself, as JSON. A mesh
-- cloud's `sha256` is its content address: the SHA-256 of the file's hash and the sampling, so
-- that one file sampled two ways gives two clouds.
ALTER TABLE clouds ADD COLUMN source TEXT NOT NULL DEFAULT 'points' CHECK (source IN ('points', 'mesh'));
ALTER TABLE clouds ADD COLUMN mesh TEXT;
