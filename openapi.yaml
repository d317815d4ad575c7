openapi: 3.1.0
jsonSchemaDialect: https://json-schema.org/draft/2020-12/schema
info:
  title: cssm reconstruction service
  version: 0.1.0
  license:
    name: MIT OR Apache-2.0
    identifier: MIT OR Apache-2.0
  summary: Point cloud in, closed regular triangle mesh and conformal sphere map out.
  description: |
    The HTTP API of `cssm serve` (SPEC §7). Upload a point cloud once (content-addressed by
    its SHA-256), start reconstruction jobs on it, follow them by polling (with `ETag`) or by
    server-sent events, and download the mesh in glTF binary, PLY or OBJ, the report as JSON
    or SVG, and training snapshots.

    ```sh
    # upload a cloud, start a job, follow it, download the mesh
    curl -sS --data-binary @igea.ply -H 'Content-Type: application/octet-stream' http://127.0.0.1:8080/v1/clouds
    curl -sS -H 'Content-Type: application/json' -d '{"cloud_id": "<id>", "frequency": 16}' http://127.0.0.1:8080/v1/jobs
    curl -sS -N http://127.0.0.1:8080/v1/jobs/<job>/events
    curl -sS -o mesh.glb http://127.0.0.1:8080/v1/jobs/<job>/mesh.glb
    # or all in one: the file and the parameters together
    curl -sS -F file=@igea.ply -F 'params={"frequency": 16}' http://127.0.0.1:8080/v1/jobs
    ```

    Conventions that hold for every operation:

    * Every error is `application/problem+json` (RFC 9457, schema `Problem`) with a stable
      `type`, the path `/problems/<kind>` of this service, whose page (`GET`, HTML) says what
      went wrong and how to fix it; `field` names the offending parameter
      and `limit` the server limit that was exceeded, where there is one. The one exception
      is `GET /readyz`, whose `503` carries the same JSON body as its `200`.
    * A path this document does not list answers `404` (`NotFound`); a listed path asked
      with a method it does not list answers `405` (`MethodNotAllowed`), see
      `x-cssm-fallback-responses`. `HEAD` is served wherever `GET` is (same headers, no body).
    * Any operation may answer `500` (`InternalError`) when the server's database or disk
      fails, or a handler panics.
    * An operation that writes (uploads, job creation, cancel, deletes) answers `507`
      (`InsufficientStorage`, type `insufficient-storage`) when the data folder's disk is
      full, its quota is used up or a file-size limit is reached, and `503`
      (`StorageUnavailable`, type `storage-unavailable`) when the data folder is read-only,
      not writable or missing, or the S3 blob store (`--blob-store`) cannot be reached; nothing is stored then, and the same request succeeds once
      the space or the folder is back. A download answers `503` when its file is missing
      from the data folder.
    * Every response carries `X-Request-Id`: the request's own `X-Request-Id` if it sent one,
      otherwise a fresh UUID.
    * Ids are UUIDv7 strings. Timestamps are RFC 3339 in UTC.
    * `POST /v1/clouds` and `POST /v1/jobs` take an `Idempotency-Key` (the IETF httpapi
      draft): a retry with the same key and the same request (endpoint, query, content type
      and body; a form's parts by name and content, whatever its boundary) gets the first
      answer again, with `Idempotent-Replayed: true`, and creates nothing; the same key with
      another request answers `422` (`idempotency-key-mismatch`), and while the key's first
      request is still in progress `409` (`idempotency-key-in-use`). Keys are per owner and
      kept 24 hours. Only `2xx` answers are kept: after an error the key is free again.
      Finished jobs may be pruned after the server's `--job-retention`; a pruned job answers
      `404` like a deleted one.
    * Webhooks: a job created with a `callback_url` is POSTed there (the `jobFinished`
      callback of `createJob`) when it succeeds, fails or is cancelled: the body is the job
      exactly as `GET /v1/jobs/{id}` answers it then, signed as the Standard Webhooks
      specification says (`webhook-id`, `webhook-timestamp`, `webhook-signature: v1,<base64
      HMAC-SHA256 of "{webhook-id}.{webhook-timestamp}.{body}">`) with the secret the server
      holds for the caller's API key. The delivery is stored with the job's terminal state;
      anything but a `2xx` is retried with exponential backoff and jitter for up to 24 hours
      (`410 Gone` stops at once); `GET /v1/jobs/{id}/deliveries` lists every attempt.
      Callback hosts that resolve to loopback, private, link-local or other internal
      addresses are refused (`422`, `callback-url-forbidden`) unless the server runs with
      `--allow-private-callbacks`.
    * Access: when the server has API keys (`CSSM_API_KEYS`, `CSSM_API_KEYS_FILE`), every
      `/v1` operation needs `Authorization: Bearer KEY` and answers `401` (`Unauthorized`,
      with `WWW-Authenticate: Bearer`) without a valid one. Clouds and jobs belong to the key
      that created them: with another key, their ids answer `404` exactly as ids that never
      existed, and listings show only the caller's jobs. Without keys the server is open and
      everything belongs to one anonymous owner. `/healthz`, `/readyz` and `/metrics` are
      always open. CORS preflights (`OPTIONS` with `Origin`) are answered without a key when
      `CSSM_CORS_ORIGINS` allows the origin.
    * Limits per key (per owner: one API key, or the one anonymous owner without keys),
      `GET /v1/usage` shows them and where the caller stands: at most
      `max_queued_per_owner` queued and running jobs (`429`, type `too-many-jobs`, with
      `Retry-After`), at most `max_stored_bytes_per_owner` bytes of clouds and job artifacts
      (`403`, type `storage-quota-exceeded`: an upload that would exceed it, or a job while
      the key is at or over it; waiting does not help, deleting clouds or jobs does), and,
      when the server sets `rate_limit_per_s`, a request rate: a token bucket per key of
      `burst` requests refilled at `rate_limit_per_s`. Over it, any `/v1` operation answers
      `429` (type `rate-limited`, `RateLimited`) with `Retry-After`, before anything else is
      looked at. With a rate limit, every `/v1` answer carries the IETF httpapi
      ratelimit-headers draft's fields, `RateLimit-Policy: "per-key";q=<burst>;w=<seconds to
      refill>` and `RateLimit: "per-key";r=<requests left>;t=<seconds until full>` (on a
      `429`, `t` is the `Retry-After`). Requests without a valid key take no token. Queued
      jobs of several keys run in turn: each free worker takes the oldest queued job of the
      key whose last turn is longest ago, so one key's burst of jobs does not starve others.
    * Slow and oversized requests, before any operation runs (`x-cssm-fallback-responses`):
      a request target over `max_uri_bytes` answers `414`, header fields over
      `max_header_bytes` or `max_headers` answer `431`, a request body that stalls for
      `body_idle_timeout_s` or takes longer than `body_timeout_s` answers `408` and the
      connection closes. A client that does not finish its headers within
      `header_read_timeout_s` is disconnected without an answer; far beyond the header limits
      (hyper's own buffer) the answer is a bare `431` without a body, and bytes that are not
      HTTP/1.1 get a bare `400`; both close the connection.
servers:
  - url: http://127.0.0.1:8080
    description: the default of `cargo run --release` (flag `--addr`, variable `CSSM_ADDR`)
security:
  - apiKey: []
  - {}
tags:
  - name: clouds
    description: Uploaded point clouds (PLY, OBJ, XYZ/CSV, glTF binary), stored once per content and owner.
  - name: jobs
    description: Reconstruction jobs, their state machine `queued → running → succeeded | failed | cancelled`, and their progress.
  - name: artifacts
    description: |
      Files of a job. Each download has `ETag` (the quoted SHA-256 of the file),
      `Accept-Ranges: bytes`, answers `If-None-Match` with `304`, and a single
      `Range: bytes=a-b`, `bytes=a-` or `bytes=-n` with `206` (or `416` when it starts past
      the end, is inverted or empty). A `Range` with several ranges, or one that does not
      parse, is ignored (`200`). The body is sent chunked, without `Content-Length`; the
      job's `artifacts` give each file's size.
      A name that is not one of these files answers `404` once the job has finished and
      `409` (job-not-finished) before.
  - name: usage
    description: What the caller's key holds and may hold (limits per key).
  - name: operations
    description: Health, readiness and Prometheus metrics.
  - name: web
    description: |
      The web page (`web/` in the repository, embedded in the binary): `GET /` and its files
      under `/app/`. It is a client of the `/v1` operations above (upload, parameters, the job
      list, live progress, cancel and delete, the 3D viewer, the report, downloads) and
      needs no key itself; with API keys it asks for one and sends it as
      `Authorization: Bearer`. Every file has a strong `ETag` (its SHA-256) and
      `Cache-Control: no-cache`; `If-None-Match` answers `304`.

x-cssm-fallback-responses:
  description: What the router answers outside the operations listed under `paths`, and to any request over the server's request limits.
  unknown-path:
    $ref: '#/components/responses/NotFound'
  unlisted-method:
    $ref: '#/components/responses/MethodNotAllowed'
  uri-too-long:
    $ref: '#/components/responses/UriTooLong'
  headers-too-large:
    $ref: '#/components/responses/HeadersTooLarge'
  request-timeout:
    $ref: '#/components/responses/RequestTimeout'

paths:
  /v1/clouds:
    post:
      tags: [clouds]
      operationId: uploadCloud
      summary: Upload a point cloud
      description: |
        The body is the file itself (`application/octet-stream`; no `Content-Type` and curl's
        `--data-binary` default `application/x-www-form-urlencoded` are taken as the same), or
        a `multipart/form-data` form whose `file` field is the file (fields before it are
        ignored, fields after it are not read). The upload streams to disk while it is hashed
        and held to `max_upload_bytes`; then it is parsed and checked (enough distinct,
        non-coplanar, finite points; at most `max_points`).

        The format is detected from the content unless `format` names it. An upload whose
        bytes are identical to a stored cloud is not parsed again: it answers `200` with the
        stored cloud (whatever `format` says this time).

        **Meshes.** A file with faces (PLY `face` or `tristrips`, OBJ `f`, glTF triangle
        primitives) is not read as the bag of its vertices, which sit where the mesh's detail
        is: its surface is sampled uniformly by area, `sample_points` points (default 50000)
        with `seed` (default 0), and the cloud records `source: mesh` with the mesh's face and
        vertex counts, area and sampling. The same file sampled the same way is the same
        cloud; another count or seed is another cloud. A job on such a cloud also measures the
        result against the mesh's own surface (`result.input_surface`, and `input.surface_fit`
        in `report.json`). `sample_points` and `seed` are ignored for files without faces.

        With an `Idempotency-Key`, a retry gets the first answer (`201` stays `201`), and a
        form's fields after `file` are read too (they are part of the request's
        fingerprint).

        ```sh
        curl -sS --data-binary @igea.ply -H 'Content-Type: application/octet-stream' 'http://127.0.0.1:8080/v1/clouds?format=ply'
        curl -sS -F file=@igea.ply http://127.0.0.1:8080/v1/clouds
        ```
      parameters:
        - name: format
          in: query
          required: false
          description: |
            The file's format, case-insensitive, with or without a leading dot: `ply`, `obj`,
            `xyz` (also `csv`, `txt`), `glb` (also `gltf`; glTF binary). Empty or absent:
            detect from the content. The cloud's `format` reports the canonical name
            (`ply`, `obj`, `xyz`, `gltf`).
          schema:
            type: string
            enum: [ply, obj, xyz, csv, txt, glb, gltf, '']
          example: ply
        - name: sample_points
          in: query
          required: false
          description: |
            For a file with faces: how many points to sample from its surface, uniformly by
            area (1 to the server's `max_points`; default 50000). Anything else is `422`
            naming `sample_points`.
          schema:
            type: integer
            minimum: 1
          example: 50000
        - name: seed
          in: query
          required: false
          description: For a file with faces, the sampling's seed (an unsigned 64-bit integer; default 0).
          schema:
            type: integer
            minimum: 0
            maximum: 18446744073709551615
          example: 0
        - $ref: '#/components/parameters/IdempotencyKey'
      requestBody:
        required: true
        content:
          application/octet-stream:
            schema:
              type: string
              contentMediaType: application/octet-stream
          application/x-www-form-urlencoded:
            schema:
              description: Taken as the raw file (what `curl --data-binary @file` sends by default).
              type: string
              contentMediaType: application/octet-stream
          multipart/form-data:
            schema:
              type: object
              required: [file]
              properties:
                file:
                  type: string
                  contentMediaType: application/octet-stream
                  description: The point cloud file.
      responses:
        '201':
          description: Stored as a new cloud.
          headers:
            Location:
              $ref: '#/components/headers/Location'
            Idempotent-Replayed:
              $ref: '#/components/headers/IdempotentReplayed'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Cloud'
        '200':
          description: The same bytes were uploaded before; this is that cloud.
          headers:
            Location:
              $ref: '#/components/headers/Location'
            Idempotent-Replayed:
              $ref: '#/components/headers/IdempotentReplayed'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Cloud'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '403':
          $ref: '#/components/responses/StorageQuotaExceeded'
        '400':
          $ref: '#/components/responses/BadRequest'
        '413':
          $ref: '#/components/responses/PayloadTooLarge'
        '409':
          $ref: '#/components/responses/Conflict'
        '415':
          $ref: '#/components/responses/UnsupportedMediaType'
        '422':
          $ref: '#/components/responses/UnprocessableContent'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/ServiceUnavailable'
        '507':
          $ref: '#/components/responses/InsufficientStorage'

  /v1/clouds/{id}:
    parameters:
      - $ref: '#/components/parameters/CloudId'
    get:
      tags: [clouds]
      operationId: getCloud
      summary: A cloud's summary
      responses:
        '200':
          description: The cloud.
          headers:
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Cloud'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '500':
          $ref: '#/components/responses/InternalError'
    delete:
      tags: [clouds]
      operationId: deleteCloud
      summary: Delete a cloud
      description: Refused (`409`, cloud-in-use) while a queued or running job uses it. Finished jobs keep their `cloud_id`.
      responses:
        '204':
          description: Deleted.
          headers:
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '409':
          $ref: '#/components/responses/Conflict'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StorageUnavailable'
        '507':
          $ref: '#/components/responses/InsufficientStorage'

  /v1/jobs:
    post:
      tags: [jobs]
      operationId: createJob
      summary: Start a reconstruction job
      parameters:
        - $ref: '#/components/parameters/IdempotencyKey'
      description: |
        Either JSON parameters naming a stored cloud (`cloud_id`), or the one-shot form: a
        `multipart/form-data` body with the cloud as `file` and, optionally, the parameters
        as a `params` field (the same JSON, without `cloud_id`). In the one-shot form the
        cloud is stored (as by `POST /v1/clouds`, format detected from the content; a file
        with faces is sampled as there, with the query's `sample_points` and `seed`) before
        the parameters are checked.

        Parameters not given come from the `preset` (default `default`). Unknown fields are
        an error (`422`). The job is in the database, `queued`, when the `202` is sent (its
        body is the job as queued). A key with `max_queued_per_owner` jobs queued or running
        gets `429` (`too-many-jobs`), and so does everyone when `queue_capacity` jobs are
        queued (`queue-full`), both with `Retry-After`; a key at or over
        `max_stored_bytes_per_owner` gets `403` (`storage-quota-exceeded`). Queued jobs run
        in turn across keys (oldest first within a key).

        With an `Idempotency-Key`, the job and its answer are stored in one transaction: a
        client that retries a job creation (after a time-out, a dropped connection, a
        restarted server) with the same key and request gets the first `202` again and never
        a second job.

        With a `callback_url` (in the JSON body, or in the one-shot form's `params`), the job
        is POSTed there when it ends (the `jobFinished` callback below). The URL is checked
        here: an absolute `http`/`https` URL of at most 2048 bytes without user name,
        password or fragment (else `422` `callback-url`), whose host resolves only to public
        addresses (else `422` `callback-url-forbidden`, unless the server runs with
        `--allow-private-callbacks`), and the server must have a webhook secret for the
        caller's key (else `422` `webhook-secret-missing`: webhooks are never sent unsigned).

        ```sh
        curl -sS -H 'Content-Type: application/json' -d '{"cloud_id": "0193b5c2-7a1e-7c3e-9a55-3f6f1d2a4b10", "frequency": 16, "epochs": 80}' http://127.0.0.1:8080/v1/jobs
        curl -sS -F file=@igea.ply -F 'params={"frequency": 8, "epochs": 20}' http://127.0.0.1:8080/v1/jobs
        ```
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/JobRequest'
            examples:
              small:
                summary: A quick job
                value: {cloud_id: 0193b5c2-7a1e-7c3e-9a55-3f6f1d2a4b10, frequency: 8, epochs: 20, refine_iterations: 5}
              paper:
                summary: The paper's schedule exactly
                value: {cloud_id: 0193b5c2-7a1e-7c3e-9a55-3f6f1d2a4b10, preset: paper}
              explicit:
                summary: Every training parameter
                value:
                  cloud_id: 0193b5c2-7a1e-7c3e-9a55-3f6f1d2a4b10
                  method: cssm
                  mapping: conformal
                  target_vertices: 2562
                  epochs: 80
                  alpha: [0.01, 0.001]
                  sigma: [0.3, 0.03]
                  seed: 7
                  cutoff: 0.000001
                  snapshot_every: 10
                  refine_iterations: 30
          multipart/form-data:
            schema:
              type: object
              required: [file]
              additionalProperties: false
              properties:
                file:
                  type: string
                  contentMediaType: application/octet-stream
                  description: The point cloud file.
                params:
                  description: A `JobRequest` without `cloud_id`, as a JSON text.
                  type: string
                  contentMediaType: application/json
                  contentSchema:
                    $ref: '#/components/schemas/JobRequest'
            encoding:
              params:
                contentType: application/json, text/plain
      responses:
        '202':
          description: Accepted and queued; `Location` is the job.
          headers:
            Location:
              $ref: '#/components/headers/Location'
            Idempotent-Replayed:
              $ref: '#/components/headers/IdempotentReplayed'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Job'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/StorageQuotaExceeded'
        '400':
          $ref: '#/components/responses/BadRequest'
        '409':
          $ref: '#/components/responses/Conflict'
        '413':
          $ref: '#/components/responses/PayloadTooLarge'
        '415':
          $ref: '#/components/responses/UnsupportedMediaType'
        '422':
          $ref: '#/components/responses/UnprocessableContent'
        '429':
          $ref: '#/components/responses/TooManyRequests'
        '500':
          $ref: '#/components/responses/InternalError'
        '507':
          $ref: '#/components/responses/InsufficientStorage'
        '503':
          $ref: '#/components/responses/ServiceUnavailable'
      callbacks:
        jobFinished:
          '{$request.body#/callback_url}':
            post:
              summary: The job reached a terminal state
              description: |
                Sent once per job, when it succeeds, fails or is cancelled, and retried until
                the receiver answers `2xx` (for up to 24 hours after the first attempt, with
                exponential backoff and jitter: about 30 s, 1 min, 2 min, … up to 1 h between
                attempts); `410 Gone` stops the retries. Redirects are not followed; each
                attempt has `--webhook-timeout-s` (default 10 s) to get the receiver's status.

                Verify it as the Standard Webhooks specification says: compute HMAC-SHA256
                with the key (the base64 after `whsec_` in your secret, decoded) over
                `{webhook-id}.{webhook-timestamp}.{raw body}`, base64 it, and compare it in
                constant time with each space-separated `v1,<signature>` of
                `webhook-signature`; refuse timestamps far from now (replays) and use
                `webhook-id` to drop repeats (a retry after a lost answer has the same id).
              parameters:
                - name: webhook-id
                  in: header
                  required: true
                  description: The delivery's id (`msg_` and 32 hex digits), the same on every retry.
                  schema: {type: string, pattern: '^msg_[0-9a-f]{32}$'}
                - name: webhook-timestamp
                  in: header
                  required: true
                  description: Unix seconds of this attempt.
                  schema: {type: string, pattern: '^[0-9]+$'}
                - name: webhook-signature
                  in: header
                  required: true
                  description: '`v1,` and the base64 HMAC-SHA256 of `{webhook-id}.{webhook-timestamp}.{body}`.'
                  schema: {type: string, pattern: '^v1,[A-Za-z0-9+/]{43}=$'}
                - name: User-Agent
                  in: header
                  required: true
                  schema: {type: string, pattern: '^cssm-webhooks/'}
              requestBody:
                required: true
                content:
                  application/json:
                    schema:
                      $ref: '#/components/schemas/Job'
              responses:
                '2XX':
                  description: Delivered; nothing more is sent for this job.
                '410':
                  description: The receiver does not want it; no more attempts.
                default:
                  description: Not delivered; retried later.
    get:
      tags: [jobs]
      operationId: listJobs
      summary: List jobs, newest first
      description: |
        Pages of at most `limit` jobs, newest first. Pass `next_cursor` back as `cursor` for
        the next page; `next_cursor` is `null` on the last page. The `ETag` is the SHA-256 of
        the page: poll with `If-None-Match` and get `304` until anything on it changed (a
        job's state, progress or artifacts, a job created or deleted).

        ```sh
        curl -sS 'http://127.0.0.1:8080/v1/jobs?state=running&limit=10'
        curl -sS -i -H 'If-None-Match: "<etag>"' http://127.0.0.1:8080/v1/jobs
        ```
      parameters:
        - $ref: '#/components/parameters/IfNoneMatch'
        - name: state
          in: query
          required: false
          schema:
            $ref: '#/components/schemas/JobState'
        - name: limit
          in: query
          required: false
          schema:
            type: integer
            minimum: 1
            maximum: 100
            default: 20
        - name: cursor
          in: query
          required: false
          description: The `next_cursor` of the previous page.
          schema:
            type: string
            pattern: '^[1-9][0-9]*$'
      responses:
        '200':
          description: A page of jobs.
          headers:
            ETag:
              $ref: '#/components/headers/BodyETag'
            Cache-Control:
              $ref: '#/components/headers/NoCache'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobList'
        '304':
          description: The page is unchanged since the `ETag` given in `If-None-Match`.
          headers:
            ETag:
              $ref: '#/components/headers/BodyETag'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '400':
          $ref: '#/components/responses/BadRequest'
        '422':
          $ref: '#/components/responses/UnprocessableContent'
        '500':
          $ref: '#/components/responses/InternalError'

  /v1/jobs/{id}:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [jobs]
      operationId: getJob
      summary: A job's state, progress and result
      description: |
        Poll with `If-None-Match` set to the last `ETag`: `304` while nothing changed.

        ```sh
        curl -sS -i -H 'If-None-Match: "<etag>"' http://127.0.0.1:8080/v1/jobs/<id>
        ```
      parameters:
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: The job.
          headers:
            ETag:
              $ref: '#/components/headers/JobETag'
            Cache-Control:
              description: Always `no-cache`.
              required: true
              schema:
                type: string
                const: no-cache
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Job'
        '304':
          description: Unchanged since the `ETag` given in `If-None-Match`.
          headers:
            ETag:
              $ref: '#/components/headers/JobETag'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '500':
          $ref: '#/components/responses/InternalError'
    delete:
      tags: [jobs]
      operationId: deleteJob
      summary: Delete a finished job with its events and files
      description: Only a finished (`succeeded`, `failed` or `cancelled`) job can be deleted; cancel it first.
      responses:
        '204':
          description: Deleted.
          headers:
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '409':
          $ref: '#/components/responses/Conflict'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StorageUnavailable'
        '507':
          $ref: '#/components/responses/InsufficientStorage'

  /v1/jobs/{id}/cancel:
    parameters:
      - $ref: '#/components/parameters/JobId'
    post:
      tags: [jobs]
      operationId: cancelJob
      summary: Cancel a job
      description: |
        A queued job is `cancelled` at once. A running one gets `cancel_requested: true` and
        stops at its next check (within about a thousand training steps); the body shows it
        still `running` then. A job that finishes in between ends in the state it reached.
      responses:
        '202':
          description: Cancelled, or cancellation requested.
          headers:
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Job'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '409':
          $ref: '#/components/responses/Conflict'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StorageUnavailable'
        '507':
          $ref: '#/components/responses/InsufficientStorage'

  /v1/jobs/{id}/events:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [jobs]
      operationId: jobEvents
      summary: Follow a job as server-sent events
      description: |
        Every event the job emitted after `Last-Event-ID` (all of them without it), then live
        ones; the stream ends after the event `state` with a terminal state. Event ids are
        `1, 2, 3, …` per job without gaps, and every event is stored, so reconnecting with
        the last id seen loses and repeats nothing, across server restarts too. A comment
        line `: keep-alive` is sent every 10 s of silence. Every `data` is one JSON object;
        `x-sse-events` gives the schema of each event name:

        * `state`: a state change (`queued`, `running` with its `attempt`, a terminal state
          with the `result` or `error`, `queued` again with a `reason` after a restart).
        * `progress`: at least once a second while training (`--progress-interval-s`), and
          at each stage change (`wrapping`, `training`, `refining`, `measuring`; `wrapping`
          and `measuring` send nothing in between, `refining` its iterations): epoch,
          fraction done, α, σ, mean distance to the winner, ETA.
        * `snapshot`: a snapshot mesh is ready (`snapshot_every`).
        * `resumed`: the job resumed from the checkpoint of this epoch.

        ```sh
        curl -sS -N -H 'Last-Event-ID: 12' http://127.0.0.1:8080/v1/jobs/<id>/events
        ```
      parameters:
        - name: Last-Event-ID
          in: header
          required: false
          description: The id of the last event received; the stream starts after it.
          schema:
            type: string
            pattern: '^\s*[0-9]+\s*$'
      responses:
        '200':
          description: The event stream.
          headers:
            Cache-Control:
              required: true
              schema:
                type: string
                const: no-cache
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            text/event-stream:
              schema:
                type: string
                description: 'Lines `id: <n>`, `event: <name>`, `data: <json>`, then a blank line, per event.'
              example: |
                id: 1
                event: state
                data: {"state":"queued"}

                id: 2
                event: state
                data: {"attempt":1,"state":"running"}

                id: 3
                event: progress
                data: {"stage":"training"}

                id: 4
                event: progress
                data: {"alpha":0.0031,"elapsed_s":0.5,"epoch":0,"epochs":20,"eta_s":9.5,"fraction":0.05,"mean_winner_distance":0.0042,"sigma":0.16,"stage":"training"}
          x-sse-events:
            state:
              $ref: '#/components/schemas/StateEvent'
            progress:
              $ref: '#/components/schemas/Progress'
            snapshot:
              $ref: '#/components/schemas/SnapshotEvent'
            resumed:
              $ref: '#/components/schemas/ResumedEvent'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '400':
          $ref: '#/components/responses/BadRequest'
        '404':
          $ref: '#/components/responses/NotFound'
        '500':
          $ref: '#/components/responses/InternalError'

  /v1/jobs/{id}/deliveries:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [jobs]
      operationId: jobDeliveries
      summary: The job's webhook deliveries and their attempts
      description: |
        The webhook of a job created with a `callback_url` (one delivery, stored when the job
        ended; none before, and none for a job without `callback_url`): its state (`pending`
        until a `2xx`, then `delivered`; `failed` after `410 Gone` or 24 hours of retries),
        when the next attempt is due, and every attempt with its time, duration and the
        receiver's status code or why there was none (a time-out, a refused address, a
        connection error). Another key's job answers `404`, as everywhere.

        ```sh
        curl -sS http://127.0.0.1:8080/v1/jobs/<id>/deliveries
        ```
      responses:
        '200':
          description: The deliveries, oldest first.
          headers:
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/DeliveryList'
              example:
                items:
                  - id: msg_0193b5c301d27f008c1b2b9e3c4d5e6f
                    event: job.succeeded
                    url: https://hooks.example.com/cssm
                    state: delivered
                    created_at: '2026-12-21T15:04:05.123Z'
                    next_attempt_at: null
                    finished_at: '2026-12-21T15:04:36.900Z'
                    attempts:
                      - {n: 1, at: '2026-12-21T15:04:05.130Z', duration_ms: 412, status_code: 503, error: null}
                      - {n: 2, at: '2026-12-21T15:04:36.450Z', duration_ms: 450, status_code: 200, error: null}
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '500':
          $ref: '#/components/responses/InternalError'

  /v1/jobs/{id}/mesh.glb:
    x-router-route: /v1/jobs/{id}/{name}
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [artifacts]
      operationId: getMeshGlb
      summary: The mesh as glTF binary
      description: |
        Positions in the cloud's coordinates, the sphere map as a vertex attribute, and the
        run's parameters and summary in the asset's `extras`.

        ```sh
        curl -sS -o mesh.glb http://127.0.0.1:8080/v1/jobs/<id>/mesh.glb
        curl -sS -r 0-1023 http://127.0.0.1:8080/v1/jobs/<id>/mesh.glb | xxd | head
        ```
      parameters:
        - $ref: '#/components/parameters/Range'
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: The whole file.
          headers:
            ETag:
              $ref: '#/components/headers/ArtifactETag'
            Accept-Ranges:
              $ref: '#/components/headers/AcceptRanges'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            model/gltf-binary:
              schema:
                type: string
                contentMediaType: model/gltf-binary
        '206':
          $ref: '#/components/responses/PartialGlb'
        '304':
          $ref: '#/components/responses/ArtifactNotModified'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '409':
          $ref: '#/components/responses/Conflict'
        '416':
          $ref: '#/components/responses/RangeNotSatisfiable'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StorageUnavailable'

  /v1/jobs/{id}/dome.glb:
    x-router-route: /v1/jobs/{id}/{name}
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [artifacts]
      operationId: getDomeGlb
      summary: The trained dome of a remeshed job as glTF binary
      description: |
        Only for a job that ran the remeshing stage (`remesh: true`; 404 otherwise): the
        trained dome under its mesh, vertex i neuron i with its sphere point `n_i` (`_SPHERE`)
        and `_LOG_M`, the same connectivity for every job at one frequency, so that domes of
        different jobs correspond vertex for vertex.

        ```sh
        curl -sS -o dome.glb http://127.0.0.1:8080/v1/jobs/<id>/dome.glb
        ```
      parameters:
        - $ref: '#/components/parameters/Range'
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: The whole file.
          headers:
            ETag:
              $ref: '#/components/headers/ArtifactETag'
            Accept-Ranges:
              $ref: '#/components/headers/AcceptRanges'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            model/gltf-binary:
              schema:
                type: string
                contentMediaType: model/gltf-binary
        '206':
          $ref: '#/components/responses/PartialGlb'
        '304':
          $ref: '#/components/responses/ArtifactNotModified'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '409':
          $ref: '#/components/responses/Conflict'
        '416':
          $ref: '#/components/responses/RangeNotSatisfiable'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StorageUnavailable'

  /v1/jobs/{id}/mesh.ply:
    x-router-route: /v1/jobs/{id}/{name}
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [artifacts]
      operationId: getMeshPly
      summary: The mesh as binary PLY
      parameters:
        - $ref: '#/components/parameters/Range'
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: The whole file.
          headers:
            ETag:
              $ref: '#/components/headers/ArtifactETag'
            Accept-Ranges:
              $ref: '#/components/headers/AcceptRanges'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/x-ply:
              schema:
                type: string
                contentMediaType: application/x-ply
        '206':
          description: The requested byte range.
          headers:
            ETag:
              $ref: '#/components/headers/ArtifactETag'
            Accept-Ranges:
              $ref: '#/components/headers/AcceptRanges'
            Content-Range:
              $ref: '#/components/headers/ContentRange'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/x-ply:
              schema:
                type: string
        '304':
          $ref: '#/components/responses/ArtifactNotModified'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '409':
          $ref: '#/components/responses/Conflict'
        '416':
          $ref: '#/components/responses/RangeNotSatisfiable'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StorageUnavailable'

  /v1/jobs/{id}/mesh.obj:
    x-router-route: /v1/jobs/{id}/{name}
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [artifacts]
      operationId: getMeshObj
      summary: The mesh as Wavefront OBJ
      parameters:
        - $ref: '#/components/parameters/Range'
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: The whole file.
          headers:
            ETag:
              $ref: '#/components/headers/ArtifactETag'
            Accept-Ranges:
              $ref: '#/components/headers/AcceptRanges'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            model/obj:
              schema:
                type: string
        '206':
          description: The requested byte range.
          headers:
            ETag:
              $ref: '#/components/headers/ArtifactETag'
            Accept-Ranges:
              $ref: '#/components/headers/AcceptRanges'
            Content-Range:
              $ref: '#/components/headers/ContentRange'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            model/obj:
              schema:
                type: string
        '304':
          $ref: '#/components/responses/ArtifactNotModified'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '409':
          $ref: '#/components/responses/Conflict'
        '416':
          $ref: '#/components/responses/RangeNotSatisfiable'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StorageUnavailable'

  /v1/jobs/{id}/report.json:
    x-router-route: /v1/jobs/{id}/{name}
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [artifacts]
      operationId: getReportJson
      summary: The run report (SPEC §6)
      parameters:
        - $ref: '#/components/parameters/Range'
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: The whole report.
          headers:
            ETag:
              $ref: '#/components/headers/ArtifactETag'
            Accept-Ranges:
              $ref: '#/components/headers/AcceptRanges'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Report'
        '206':
          description: The requested byte range (not JSON on its own).
          headers:
            ETag:
              $ref: '#/components/headers/ArtifactETag'
            Accept-Ranges:
              $ref: '#/components/headers/AcceptRanges'
            Content-Range:
              $ref: '#/components/headers/ContentRange'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                type: string
        '304':
          $ref: '#/components/responses/ArtifactNotModified'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '409':
          $ref: '#/components/responses/Conflict'
        '416':
          $ref: '#/components/responses/RangeNotSatisfiable'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StorageUnavailable'

  /v1/jobs/{id}/report.svg:
    x-router-route: /v1/jobs/{id}/{name}
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [artifacts]
      operationId: getReportSvg
      summary: The run report as a figure (angle histogram, distortion, fit)
      parameters:
        - $ref: '#/components/parameters/Range'
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: The whole figure.
          headers:
            ETag:
              $ref: '#/components/headers/ArtifactETag'
            Accept-Ranges:
              $ref: '#/components/headers/AcceptRanges'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            image/svg+xml:
              schema:
                type: string
        '206':
          description: The requested byte range.
          headers:
            ETag:
              $ref: '#/components/headers/ArtifactETag'
            Accept-Ranges:
              $ref: '#/components/headers/AcceptRanges'
            Content-Range:
              $ref: '#/components/headers/ContentRange'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            image/svg+xml:
              schema:
                type: string
        '304':
          $ref: '#/components/responses/ArtifactNotModified'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '409':
          $ref: '#/components/responses/Conflict'
        '416':
          $ref: '#/components/responses/RangeNotSatisfiable'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StorageUnavailable'

  /v1/jobs/{id}/snapshots/{epoch}.glb:
    x-router-route: /v1/jobs/{id}/snapshots/{file}
    parameters:
      - $ref: '#/components/parameters/JobId'
      - name: epoch
        in: path
        required: true
        description: An epoch at which a snapshot was taken (a multiple of `snapshot_every`); see the `snapshot` events and the job's `artifacts`.
        schema:
          type: integer
          minimum: 1
    get:
      tags: [artifacts]
      operationId: getSnapshot
      summary: The network at an epoch, as glTF binary
      description: |
        Available while the job runs, as soon as the `snapshot` event names it. A snapshot
        that does not exist is `404`, before the job has finished too.
      parameters:
        - $ref: '#/components/parameters/Range'
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: The whole file.
          headers:
            ETag:
              $ref: '#/components/headers/ArtifactETag'
            Accept-Ranges:
              $ref: '#/components/headers/AcceptRanges'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            model/gltf-binary:
              schema:
                type: string
        '206':
          $ref: '#/components/responses/PartialGlb'
        '304':
          $ref: '#/components/responses/ArtifactNotModified'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '404':
          $ref: '#/components/responses/NotFound'
        '416':
          $ref: '#/components/responses/RangeNotSatisfiable'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StorageUnavailable'

  /v1/usage:
    get:
      tags: [usage]
      operationId: getUsage
      summary: What the caller's key holds, and its limits
      description: |
        For the calling key (the anonymous owner without keys): its jobs by state, its
        clouds, the bytes it stores (its clouds' upload sizes, and its jobs' artifacts:
        meshes, reports, snapshots), the server's limits per key, and, when the server has a
        rate limit, the key's token bucket after this request (the same numbers as this
        answer's `RateLimit`). Counting this request: it takes a token like any other.

        ```sh
        curl -sS -H 'Authorization: Bearer KEY' http://127.0.0.1:8080/v1/usage
        ```
      responses:
        '200':
          description: The caller's usage.
          headers:
            RateLimit:
              $ref: '#/components/headers/RateLimit'
            RateLimit-Policy:
              $ref: '#/components/headers/RateLimitPolicy'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Usage'
              example:
                owner: 3f0c1b8a9d2e4f6a7b8c9d0e1f2a3b4c
                jobs: {queued: 2, running: 1, succeeded: 14, failed: 0, cancelled: 3}
                active_jobs: 3
                clouds: 2
                stored_bytes: {clouds: 2458112, artifacts: 5210934, total: 7669046}
                limits:
                  max_queued_per_owner: 16
                  max_stored_bytes_per_owner: 1073741824
                  queue_capacity: 64
                  rate_limit: {per_second: 10, burst: 60, policy: '"per-key";q=60;w=6'}
                rate_limit: {remaining: 59, reset_s: 1}
        '401':
          $ref: '#/components/responses/Unauthorized'
        '429':
          $ref: '#/components/responses/RateLimited'
        '500':
          $ref: '#/components/responses/InternalError'

  /problems/:
    get:
      tags: [operations]
      operationId: problemTypes
      security: []
      summary: The list of problem types
      description: An HTML page linking every problem type's page.
      responses:
        '200':
          description: The list.
          headers:
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            text/html:
              schema:
                type: string

  /problems/{kind}:
    get:
      tags: [operations]
      operationId: problemType
      security: []
      summary: What a problem type means
      description: |
        A short HTML page for one kind of error (the `type` of a problem answer): its usual
        status, what went wrong and how to fix it.
      parameters:
        - name: kind
          in: path
          required: true
          description: |
            The kind, as in the problem's `type` after `/problems/` (it may hold one `/`, as in
            `unreadable-cloud/truncated`); `GET /problems/` lists them. An unknown kind is `404`.
          schema:
            type: string
            pattern: '^[a-z0-9-]+(/[a-z0-9_-]+)?$'
          example: unreadable-cloud/truncated
      responses:
        '200':
          description: The page.
          headers:
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            text/html:
              schema:
                type: string
        '404':
          $ref: '#/components/responses/NotFound'

  /:
    get:
      tags: [web]
      operationId: webPage
      security: []
      summary: The web page
      description: |
        The page (HTML); its scripts, styles and three.js come from `/app/{file}`, nothing from
        elsewhere. When the server has API keys, its `<html>` element carries
        `data-auth="required"` and the page asks for a key before calling `/v1`.
      parameters:
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: The page.
          headers:
            ETag:
              $ref: '#/components/headers/BodyETag'
            Cache-Control:
              $ref: '#/components/headers/NoCache'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            text/html:
              schema:
                type: string
        '304':
          description: Unchanged since the `ETag` given in `If-None-Match`.
          headers:
            ETag:
              $ref: '#/components/headers/BodyETag'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'

  /app/{file}:
    get:
      tags: [web]
      operationId: webFile
      security: []
      summary: A file of the web page
      description: |
        The page's scripts (`app.js`, `api.js`, `viewer.js`), its style sheet (`style.css`)
        and the vendored three.js (`vendor/three/…`, with its `LICENSE`), all embedded in the
        binary. Any other name is `404`.
      parameters:
        - name: file
          in: path
          required: true
          description: The file's path under `web/` in the repository (it may hold `/`).
          schema:
            type: string
            pattern: '^[A-Za-z0-9._-]+(/[A-Za-z0-9._-]+)*$'
          example: app.js
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: The file.
          headers:
            ETag:
              $ref: '#/components/headers/BodyETag'
            Cache-Control:
              $ref: '#/components/headers/NoCache'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            text/javascript:
              schema:
                type: string
            text/css:
              schema:
                type: string
            text/plain:
              schema:
                type: string
            application/json:
              schema:
                type: object
        '304':
          description: Unchanged since the `ETag` given in `If-None-Match`.
          headers:
            ETag:
              $ref: '#/components/headers/BodyETag'
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
        '404':
          $ref: '#/components/responses/NotFound'

  /healthz:
    get:
      tags: [operations]
      operationId: healthz
      security: []
      summary: Liveness
      responses:
        '200':
          description: The process serves requests.
          headers:
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                type: object
                required: [status]
                additionalProperties: false
                properties:
                  status:
                    const: ok
        '500':
          $ref: '#/components/responses/InternalError'

  /readyz:
    get:
      tags: [operations]
      operationId: readyz
      security: []
      summary: Readiness
      description: '`200` when the database answers, the job dispatcher runs (always true on a `--role api` node, which runs no jobs), the data folder takes a small durable write and the blob store (with `--blob-store s3://…`) a small put and delete (`storage`) and the server is not shutting down; `503` (same body) otherwise. A `--role worker` node serves it too.'
      responses:
        '200':
          description: Ready.
          headers:
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Readiness'
              example: {database: true, workers: true, storage: true, shutting_down: false}
        '503':
          description: Not ready. Not a problem document; the body says which check failed.
          headers:
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Readiness'
              example: {database: true, workers: true, storage: true, shutting_down: true}
        '500':
          $ref: '#/components/responses/InternalError'

  /metrics:
    get:
      tags: [operations]
      operationId: metrics
      security: []
      summary: Prometheus metrics
      description: |
        Text exposition format 0.0.4: `cssm_jobs{state}` (gauge), `cssm_queue_depth` (gauge),
        `cssm_points_processed_total` (counter), `cssm_job_duration_seconds` (histogram of the
        wall time of jobs finished since the process started), `cssm_uploads_in_progress`
        (gauge); the queue of cluster mode: `cssm_node_info{node_id, role}` (this process:
        its `--node-id` and `--role`), `cssm_lease_rescues_total` (jobs this node's rescuer
        returned to the queue), `cssm_heartbeat_failures_total` (heartbeats that could not
        reach the database), `cssm_leases_lost_total` (attempts of this node stopped because
        they lost their lease, their results discarded). Counts over all owners; no job or
        owner ids. A `--role worker` node serves only `/healthz`, `/readyz` and `/metrics`.
      responses:
        '200':
          description: The metrics.
          headers:
            X-Request-Id:
              $ref: '#/components/headers/RequestId'
          content:
            text/plain; version=0.0.4:
              schema:
                type: string
              example: |
                # HELP cssm_jobs Jobs by state.
                # TYPE cssm_jobs gauge
                cssm_jobs{state="queued"} 0
                cssm_jobs{state="running"} 1
                cssm_jobs{state="succeeded"} 3
                cssm_jobs{state="failed"} 0
                cssm_jobs{state="cancelled"} 0
                # HELP cssm_queue_depth Jobs waiting for a worker.
                # TYPE cssm_queue_depth gauge
                cssm_queue_depth 0
        '500':
          $ref: '#/components/responses/InternalError'

components:
  securitySchemes:
    apiKey:
      type: http
      scheme: bearer
      description: |
        One of the server's API keys (`CSSM_API_KEYS`, `CSSM_API_KEYS_FILE`). Needed on
        every `/v1` operation when the server has keys; without keys the server is open
        (the empty requirement `{}` in `security`).
  parameters:
    CloudId:
      name: id
      in: path
      required: true
      description: The cloud's id.
      schema:
        type: string
      example: 0193b5c2-7a1e-7c3e-9a55-3f6f1d2a4b10
    JobId:
      name: id
      in: path
      required: true
      description: The job's id.
      schema:
        type: string
      example: 0193b5c3-01d2-7f00-8c1b-2b9e3c4d5e6f
    IfNoneMatch:
      name: If-None-Match
      in: header
      required: false
      description: '`ETag`s (or `*`), comma-separated; weak ones (`W/"…"`) match too. A match answers `304`.'
      schema:
        type: string
    IdempotencyKey:
      name: Idempotency-Key
      in: header
      required: false
      description: |
        A key the client makes for one request, to retry it safely: 1 to 255 visible ASCII
        characters (a UUID, say), the whole field value (the draft's quoted form `"…"` works,
        its quotes part of the key). One such header at most; otherwise `400`. Per owner,
        kept 24 hours.
      schema:
        type: string
        pattern: '^[!-~]{1,255}$'
      example: 5b8e4f2a-61c9-4d7e-9a0b-3c2d1e0f9a8b
    Range:
      name: Range
      in: header
      required: false
      description: One byte range, `bytes=a-b`, `bytes=a-` or `bytes=-n`.
      schema:
        type: string
      example: bytes=0-1023

  headers:
    Location:
      description: The path of the resource.
      required: true
      schema:
        type: string
        format: uri-reference
        pattern: '^/v1/(clouds|jobs)/[^/]+$'
    IdempotentReplayed:
      description: '`true` on an answer replayed for a retried `Idempotency-Key`; absent on the first answer.'
      required: false
      schema:
        type: string
        const: 'true'
    RequestId:
      description: The request's `X-Request-Id`, or a fresh UUID.
      required: true
      schema:
        type: string
    JobETag:
      description: Changes whenever the job's representation may have changed.
      required: true
      schema:
        type: string
        pattern: '^"[^"]+-[0-9]+"$'
    BodyETag:
      description: The quoted SHA-256 of the body.
      required: true
      schema:
        type: string
        pattern: '^"[0-9a-f]{64}"$'
    NoCache:
      description: Always `no-cache` (revalidate with `If-None-Match`).
      required: true
      schema:
        type: string
        const: no-cache
    ArtifactETag:
      description: The quoted SHA-256 of the file.
      required: true
      schema:
        type: string
        pattern: '^"[0-9a-f]{64}"$'
    AcceptRanges:
      required: true
      schema:
        type: string
        const: bytes
    RetryAfter:
      description: Seconds to wait before trying again.
      required: true
      schema:
        type: integer
        minimum: 1
    RateLimit:
      description: |
        With a rate limit (`rate_limit_per_s`): the caller's key's bucket after this request,
        in the IETF httpapi ratelimit-headers draft's structured form: `r` requests left now,
        `t` seconds until the bucket is full again (on a `429`, until the next request is
        allowed: the `Retry-After`). Absent without a rate limit, and outside `/v1`.
      required: false
      schema:
        type: string
        pattern: '^"per-key";r=[0-9]+;t=[0-9]+$'
      example: '"per-key";r=42;t=2'
    RateLimitPolicy:
      description: |
        With a rate limit: the policy, `q` requests at once (the bucket's size, `burst`) and
        `w` the seconds an empty bucket takes to fill again (`burst / rate_limit_per_s`,
        rounded up), so on average `q` per `w` seconds.
      required: false
      schema:
        type: string
        pattern: '^"per-key";q=[0-9]+;w=[0-9]+$'
      example: '"per-key";q=60;w=6'
    ContentRange:
      description: The range sent and the file's length.
      required: true
      schema:
        type: string
        pattern: '^bytes [0-9]+-[0-9]+/[0-9]+$'
      example: bytes 0-1023/245760
    UnsatisfiedContentRange:
      description: '`bytes */<length>`: the length of the file.'
      required: true
      schema:
        type: string
        pattern: '^bytes \*/[0-9]+$'

  responses:
    PartialGlb:
      description: The requested byte range.
      headers:
        ETag:
          $ref: '#/components/headers/ArtifactETag'
        Accept-Ranges:
          $ref: '#/components/headers/AcceptRanges'
        Content-Range:
          $ref: '#/components/headers/ContentRange'
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        model/gltf-binary:
          schema:
            type: string
    ArtifactNotModified:
      description: Unchanged since the `ETag` given in `If-None-Match`.
      headers:
        ETag:
          $ref: '#/components/headers/ArtifactETag'
        Accept-Ranges:
          $ref: '#/components/headers/AcceptRanges'
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
    BadRequest:
      description: Malformed request (type `malformed-request`) — JSON that does not parse, a broken multipart body, an interrupted upload, an unusable `Last-Event-ID`, a query string that does not parse (a repeated parameter), an `Idempotency-Key` that is empty, longer than 255 characters, not visible ASCII or sent twice (`field` is `Idempotency-Key`).
      headers:
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - properties:
                  status: {const: 400}
                  type: {const: '/problems/malformed-request'}
          example: {type: '/problems/malformed-request', title: Bad Request, status: 400, detail: 'the body is not valid JSON: key must be a string at line 1 column 2'}
    NotFound:
      description: No such cloud, job, artifact or route (type `not-found`).
      headers:
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - properties:
                  status: {const: 404}
                  type: {const: '/problems/not-found'}
          example: {type: '/problems/not-found', title: Not Found, status: 404, detail: 'no job with id "nope"'}
    MethodNotAllowed:
      description: The path exists but not with this method (type `method-not-allowed`).
      headers:
        Allow:
          description: The methods the path serves (`HEAD` wherever `GET`).
          required: true
          schema:
            type: string
            pattern: '^(GET|HEAD|POST|DELETE)(,(GET|HEAD|POST|DELETE))*$'
          example: POST,GET,HEAD
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - properties:
                  status: {const: 405}
                  type: {const: '/problems/method-not-allowed'}
          example: {type: '/problems/method-not-allowed', title: Method Not Allowed, status: 405, detail: PUT is not allowed on /v1/jobs}
    Conflict:
      description: |
        The resource is not in a state that allows this: `cloud-in-use` (a queued or running
        job uses the cloud), `job-finished` (cancel after the end), `job-not-finished`
        (delete, or download an artifact, before the end), `init-job-not-finished`
        (`init_job_id` names a job that has not succeeded), `idempotency-key-in-use` (a
        request with this `Idempotency-Key` is still in progress; retry once it is answered).
      headers:
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - properties:
                  status: {const: 409}
                  type:
                    enum:
                      - /problems/cloud-in-use
                      - /problems/job-finished
                      - /problems/job-not-finished
                      - /problems/init-job-not-finished
                      - /problems/idempotency-key-in-use
          example: {type: '/problems/job-finished', title: Conflict, status: 409, detail: job 0193b5c3-01d2-7f00-8c1b-2b9e3c4d5e6f is already succeeded}
    PayloadTooLarge:
      description: An upload over `max_upload_bytes`, or a JSON job body or one-shot `params` field over 1 MiB (type `too-large`; `limit` names which).
      headers:
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - required: [limit]
                properties:
                  status: {const: 413}
                  type: {const: '/problems/too-large'}
                  limit: {enum: [max_upload_bytes, json_body]}
          example: {type: '/problems/too-large', title: Payload Too Large, status: 413, detail: the upload exceeds the limit of 268435456 bytes, limit: max_upload_bytes}
    UnsupportedMediaType:
      description: A `Content-Type` the operation does not take (type `unsupported-media-type`).
      headers:
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - properties:
                  status: {const: 415}
                  type: {const: '/problems/unsupported-media-type'}
    RangeNotSatisfiable:
      description: The `Range` lies outside the file (type `range-not-satisfiable`).
      headers:
        Content-Range:
          $ref: '#/components/headers/UnsatisfiedContentRange'
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - properties:
                  status: {const: 416}
                  type: {const: '/problems/range-not-satisfiable'}
    UnprocessableContent:
      description: |
        Well-formed but invalid: a parameter out of range, of the wrong type, unknown or
        over a limit (type `invalid-parameter`, with `field`, and `limit` for
        `max_frequency` and `max_epochs`); a cloud that cannot be read (type
        `unreadable-cloud/<reader kind>`, e.g. `unreadable-cloud/truncated`,
        `unreadable-cloud/too_few_distinct_points`, `unreadable-cloud/empty`); a cloud with
        more than `max_points` points (type `too-many-points`, `limit: max_points`); an
        `Idempotency-Key` used before for another request or the other endpoint (type
        `idempotency-key-mismatch`, `field: Idempotency-Key`); a `callback_url` that is not
        an absolute http(s) URL or does not resolve (type `callback-url`), whose host is an
        internal address (type `callback-url-forbidden`), or for which the server has no
        webhook secret (type `webhook-secret-missing`), each with `field: callback_url`.
      headers:
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - properties:
                  status: {const: 422}
                  type:
                    anyOf:
                      - enum: ['/problems/invalid-parameter', '/problems/too-many-points', '/problems/idempotency-key-mismatch', '/problems/callback-url', '/problems/callback-url-forbidden', '/problems/webhook-secret-missing']
                      - pattern: '^/problems/unreadable-cloud/[a-z_]+$'
                  limit: {enum: [max_frequency, max_epochs, max_points]}
          example: {type: '/problems/invalid-parameter', title: Unprocessable Entity, status: 422, detail: 'alpha: both end points must be in (0, 1)', field: alpha}
    TooManyRequests:
      description: |
        The caller's key has `max_queued_per_owner` jobs queued or running (type
        `too-many-jobs`, `limit: max_queued_per_owner`; `Retry-After` is the soonest ETA of
        its running jobs, or 5 s), the queue holds `queue_capacity` jobs of all keys (type
        `queue-full`, `limit: queue_capacity`), or the key is over its request rate (type
        `rate-limited`, as `RateLimited`).
      headers:
        Retry-After:
          $ref: '#/components/headers/RetryAfter'
        RateLimit:
          $ref: '#/components/headers/RateLimit'
        RateLimit-Policy:
          $ref: '#/components/headers/RateLimitPolicy'
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - required: [limit]
                properties:
                  status: {const: 429}
                  type: {enum: ['/problems/queue-full', '/problems/too-many-jobs', '/problems/rate-limited']}
                  limit: {enum: [queue_capacity, max_queued_per_owner, rate_limit_per_s]}
          example: {type: '/problems/too-many-jobs', title: Too Many Requests, status: 429, detail: 'this key has 16 jobs queued or running, the most one key may have; retry when one has finished, or cancel one', limit: max_queued_per_owner}
    RateLimited:
      description: |
        The caller's key has used up its request rate (type `rate-limited`, `limit:
        rate_limit_per_s`): retry after `Retry-After` seconds. Only with a rate limit
        (`rate_limit_per_s`); answered before the operation looks at anything (a refused
        upload's body is read, up to 4 MiB, so the client gets the answer).
      headers:
        Retry-After:
          $ref: '#/components/headers/RetryAfter'
        RateLimit:
          description: '`"per-key";r=0;t=<the Retry-After>`.'
          required: true
          schema:
            type: string
            pattern: '^"per-key";r=0;t=[1-9][0-9]*$'
        RateLimit-Policy:
          description: The policy, as on every answer with a rate limit.
          required: true
          schema:
            type: string
            pattern: '^"per-key";q=[0-9]+;w=[0-9]+$'
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - required: [limit]
                properties:
                  status: {const: 429}
                  type: {const: '/problems/rate-limited'}
                  limit: {const: rate_limit_per_s}
          example: {type: '/problems/rate-limited', title: Too Many Requests, status: 429, detail: 'this key may make 60 requests at once and 10 per second on average; retry after 1 s', limit: rate_limit_per_s}
    StorageQuotaExceeded:
      description: |
        The caller's key stores `max_stored_bytes_per_owner` bytes or more (its clouds and its
        jobs' artifacts), or the upload would take it over (type `storage-quota-exceeded`,
        `limit: max_stored_bytes_per_owner`); nothing was stored. `403`, not `507`: the
        server has room, this key's allowance is used up, and waiting does not change that;
        delete clouds or finished jobs (`GET /v1/usage` shows what the key stores), then send
        the request again.
      headers:
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - required: [limit]
                properties:
                  status: {const: 403}
                  type: {const: '/problems/storage-quota-exceeded'}
                  limit: {const: max_stored_bytes_per_owner}
          example: {type: '/problems/storage-quota-exceeded', title: Forbidden, status: 403, detail: "this key stores 1073500000 bytes; the upload's 2458112 bytes would exceed its limit of 1073741824 bytes: delete clouds or jobs (GET /v1/usage shows what it stores)", limit: max_stored_bytes_per_owner}
    ServiceUnavailable:
      description: |
        The server is shutting down and takes no new jobs (type `unavailable`),
        `max_concurrent_uploads` uploads are being read already (type `too-many-uploads`,
        `limit: max_concurrent_uploads`, with `Retry-After`; the body is not read and the
        connection closes), or its data folder cannot be written (type `storage-unavailable`).
      headers:
        Retry-After:
          description: Seconds to wait before trying again (with `too-many-uploads`).
          required: false
          schema:
            type: integer
            minimum: 1
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - properties:
                  status: {const: 503}
                  type: {enum: ['/problems/unavailable', '/problems/too-many-uploads', '/problems/storage-unavailable']}
                  limit: {const: max_concurrent_uploads}
    Unauthorized:
      description: |
        The server has API keys and the request has no `Authorization: Bearer KEY` with one
        of them (type `unauthorized`). The detail says whether the header was missing,
        malformed or the key unknown; it never repeats the key.
      headers:
        WWW-Authenticate:
          description: The scheme to use.
          required: true
          schema:
            type: string
            pattern: '^Bearer( |$)'
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - properties:
                  status: {const: 401}
                  type: {const: '/problems/unauthorized'}
          example: {type: '/problems/unauthorized', title: Unauthorized, status: 401, detail: 'this server needs an API key: send Authorization: Bearer KEY'}
    UriTooLong:
      description: The request target (path and query) is longer than `max_uri_bytes` (type `uri-too-long`).
      headers:
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - required: [limit]
                properties:
                  status: {const: 414}
                  type: {const: '/problems/uri-too-long'}
                  limit: {const: max_uri_bytes}
          example: {type: '/problems/uri-too-long', title: URI Too Long, status: 414, detail: the request target has 9000 bytes; the limit is 8192, limit: max_uri_bytes}
    HeadersTooLarge:
      description: More header fields than `max_headers`, or more bytes of them than `max_header_bytes` (type `headers-too-large`).
      headers:
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - required: [limit]
                properties:
                  status: {const: 431}
                  type: {const: '/problems/headers-too-large'}
                  limit: {enum: [max_headers, max_header_bytes]}
          example: {type: '/problems/headers-too-large', title: Request Header Fields Too Large, status: 431, detail: the header fields have 40017 bytes; the limit is 32768, limit: max_header_bytes}
    RequestTimeout:
      description: The request body stalled for `body_idle_timeout_s` or took longer than `body_timeout_s` (type `request-timeout`); the connection closes.
      headers:
        Connection:
          required: false
          schema:
            const: close
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - required: [limit]
                properties:
                  status: {const: 408}
                  type: {const: '/problems/request-timeout'}
                  limit: {const: body_timeout_s}
          example: {type: '/problems/request-timeout', title: Request Timeout, status: 408, detail: the request body stalled for 30 s or took longer than 600 s, limit: body_timeout_s}
    StorageUnavailable:
      description: The data folder is read-only, not writable or missing (type `storage-unavailable`); nothing was stored. Retry once an operator has fixed the folder.
      headers:
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - properties:
                  status: {const: 503}
                  type: {const: '/problems/storage-unavailable'}
          example: {type: '/problems/storage-unavailable', title: Service Unavailable, status: 503, detail: "the server's data folder cannot be written; try again later"}
    InsufficientStorage:
      description: The data folder's disk is full, its quota used up, or a file-size limit reached (type `insufficient-storage`); nothing was stored. The same request succeeds once space returns.
      headers:
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - properties:
                  status: {const: 507}
                  type: {const: '/problems/insufficient-storage'}
          example: {type: '/problems/insufficient-storage', title: Insufficient Storage, status: 507, detail: "the server's data folder is out of space; try again later"}
    InternalError:
      description: A failure of the server's database or disk, or a bug (type `internal`); the detail is generic, the log has the cause.
      headers:
        X-Request-Id:
          $ref: '#/components/headers/RequestId'
      content:
        application/problem+json:
          schema:
            allOf:
              - $ref: '#/components/schemas/Problem'
              - properties:
                  status: {const: 500}
                  type: {const: '/problems/internal'}

  schemas:
    Problem:
      description: RFC 9457 problem details.
      type: object
      required: [type, title, status, detail]
      additionalProperties: false
      properties:
        type:
          description: |
            Stable per kind of error; match on this. A path of this service (a URI reference
            relative to it): `GET` on it answers a page that says what went wrong and how to
            fix it; `GET /problems/` lists every kind.
          type: string
          format: uri-reference
          pattern: '^/problems/[a-z0-9-]+(/[a-z0-9_]+)?$'
        title:
          description: The HTTP reason phrase of `status`.
          type: string
        status:
          type: integer
          minimum: 400
          maximum: 599
        detail:
          description: What was wrong, for people; names the field or limit where there is one.
          type: string
        field:
          description: The request parameter or form field at fault (a JSON path such as `alpha[0]` for a value of the wrong type).
          type: string
        limit:
          description: The server limit that was exceeded (its flag is `--max-…`, `--queue-capacity` or `--rate-limit-per-s`).
          type: string

    Uuid:
      type: string
      pattern: '^[0-9a-f]{8}-[0-9a-f]{4}-7[0-9a-f]{3}-[89ab][0-9a-f]{3}-[0-9a-f]{12}$'

    Timestamp:
      type: string
      format: date-time

    Vec3:
      type: array
      items: {type: number}
      minItems: 3
      maxItems: 3

    Pair:
      description: Start and end values of a schedule.
      type: array
      items: {type: number}
      minItems: 2
      maxItems: 2

    Cloud:
      type: object
      required: [id, points, bbox, sha256, format, bytes, created_at, source, mesh]
      additionalProperties: false
      properties:
        id:
          $ref: '#/components/schemas/Uuid'
        points:
          type: integer
          minimum: 4
        bbox:
          type: object
          required: [min, max]
          additionalProperties: false
          properties:
            min: {$ref: '#/components/schemas/Vec3'}
            max: {$ref: '#/components/schemas/Vec3'}
        sha256:
          description: |
            The cloud's content address: the SHA-256 of the uploaded bytes (identical uploads
            give the same cloud); for a mesh, of the file's SHA-256 and the sampling (the
            file's own is `mesh.file_sha256`).
          type: string
          pattern: '^[0-9a-f]{64}$'
        format:
          description: The format it was read as.
          type: string
          enum: [ply, obj, xyz, gltf]
        bytes:
          type: integer
          minimum: 1
        created_at:
          $ref: '#/components/schemas/Timestamp'
        source:
          description: '`points`: the file''s vertices are the cloud; `mesh`: the file had faces and its surface was sampled (`points` samples).'
          type: string
          enum: [points, mesh]
        mesh:
          description: For a mesh upload, what it was and how it was sampled; `null` for points.
          oneOf:
            - type: 'null'
            - $ref: '#/components/schemas/MeshSource'
      example:
        id: 0193b5c2-7a1e-7c3e-9a55-3f6f1d2a4b10
        points: 50000
        bbox: {min: [-0.41, -0.55, -0.38], max: [0.42, 0.57, 0.36]}
        sha256: 3f1c0b6a9d0f7e2c4b5a69788a1d2e3f4a5b6c7d8e9f00112233445566778899
        format: ply
        bytes: 600243
        created_at: '2026-12-13T19:59:37Z'
        source: points
        mesh: null

    MeshSource:
      type: object
      required: [faces, vertices, area, sample_points, seed, file_sha256]
      additionalProperties: false
      properties:
        faces: {type: integer, minimum: 1, description: Triangles read (polygons fanned, strips decoded).}
        vertices: {type: integer, minimum: 3}
        area: {type: number, exclusiveMinimum: 0, description: 'The surface area, in the file''s units squared.'}
        sample_points: {type: integer, minimum: 1}
        seed: {type: integer, minimum: 0}
        file_sha256: {type: string, pattern: '^[0-9a-f]{64}$'}

    SurfaceFit:
      description: |
        The result against the surface of the uploaded mesh (exact point-to-triangle
        distances, relative to the bounding-box diagonal of the mesh's vertices): every result
        vertex to that surface, and every sample of it to the result.
      type: object
      required: [mesh_to_surface, surface_to_mesh, two_sided_mean_rel, diagonal]
      additionalProperties: false
      properties:
        mesh_to_surface: {$ref: '#/components/schemas/DistanceSummary'}
        surface_to_mesh: {$ref: '#/components/schemas/DistanceSummary'}
        two_sided_mean_rel: {type: number, minimum: 0}
        diagonal: {type: number, exclusiveMinimum: 0}

    DistanceSummary:
      type: object
      required: [mean_rel, p99_rel, max_rel]
      additionalProperties: false
      properties:
        mean_rel: {type: number, minimum: 0}
        p99_rel: {type: number, minimum: 0}
        max_rel: {type: number, minimum: 0}

    Method:
      description: '`cssm`: the conformal spherical SOM (the paper''s method); `ssom`: the plain spherical SOM baseline.'
      type: string
      enum: [cssm, ssom]
    Mapping:
      description: '`conformal`: the Schwarz–Christoffel map of SPEC §4; `barycentric`: the ablation.'
      type: string
      enum: [conformal, barycentric]
    Preset:
      description: |
        `paper`: f = 16, 80 epochs, α 0.01→0.001, σ 0.3→0.1, no refine stage. `default`: the
        wrapping stage (`params.wrap`: the dome placed on the cloud's own closed surface, with
        about equal areas, so that limbs and concavities are followed instead of spanned by a
        web), one short epoch, then 60 shrink-wrapping fitting iterations. Where the wrapping
        stage declines (the cloud's surface is not a closed genus-0 solid, or the scan has a hole
        that makes its lattice solid a shell), and when the request sets any part of the training
        schedule (`epochs`, `alpha`, `sigma`, `cutoff`, `snapshot_every`, `coarse_to_fine`,
        `method` `ssom` or `mapping` `barycentric`), the default runs its sphere schedule instead:
        the paper's down to σ 0.03, coarse to fine, then 30 fitting iterations.
      type: string
      enum: [paper, default]
    JobState:
      type: string
      enum: [queued, running, succeeded, failed, cancelled]

    JobRequest:
      description: |
        Parameters of a job. Every field may be left out (or `null`); what is left out comes
        from the `preset` (on the `default` preset, a field of the training schedule selects its
        sphere schedule: see `Preset`). Unknown fields are an error.
      type: object
      additionalProperties: false
      properties:
        cloud_id:
          description: A stored cloud (required for a JSON body; not allowed in the one-shot form).
          type: [string, 'null']
        method:
          oneOf:
            - $ref: '#/components/schemas/Method'
            - type: 'null'
        frequency:
          description: Dome frequency f (10 f² + 2 vertices), at most `max_frequency` (default 64). Not together with `target_vertices`.
          type: [integer, 'null']
          minimum: 1
          maximum: 128
        target_vertices:
          description: The smallest dome with at least this many vertices. Not together with `frequency`.
          type: [integer, 'null']
          minimum: 0
        epochs:
          description: At most `max_epochs` (default 1000).
          type: [integer, 'null']
          minimum: 1
        alpha:
          description: Learning rate (α0, α1), each in (0, 1).
          oneOf:
            - type: 'null'
            - type: array
              minItems: 2
              maxItems: 2
              items:
                type: number
                exclusiveMinimum: 0
                exclusiveMaximum: 1
        sigma:
          description: Neighbourhood width in radians (σ0, σ1), each in [1e-6, 10].
          oneOf:
            - type: 'null'
            - type: array
              minItems: 2
              maxItems: 2
              items:
                type: number
                minimum: 0.000001
                maximum: 10
        mapping:
          oneOf:
            - $ref: '#/components/schemas/Mapping'
            - type: 'null'
        seed:
          type: [integer, 'null']
          minimum: 0
          maximum: 18446744073709551615
        preset:
          oneOf:
            - $ref: '#/components/schemas/Preset'
            - type: 'null'
        init_job_id:
          description: Start from the weights of this succeeded job (same frequency).
          type: [string, 'null']
        snapshot_every:
          description: A snapshot every this many epochs; 0 for none.
          type: [integer, 'null']
          minimum: 0
        cutoff:
          description: Neurons whose neighbourhood weight is below this are skipped; in [0, 1).
          type: [number, 'null']
          minimum: 0
          exclusiveMaximum: 1
        refine_iterations:
          description: Iterations of the refine stage (0 turns it off), at most 1000.
          type: [integer, 'null']
          minimum: 0
          maximum: 1000
        conformal_map:
          description: |
            Compute the mesh's own conformal sphere map once the mesh is final (default `true`):
            the `_SPHERE_CONFORMAL` and `_QC_CONFORMAL` attributes of `mesh.glb` (PLY: `cx cy cz`
            and `qc_conformal`), `conformal_map` in `report.json` and in the job's `result`.
            `false` leaves all of those out.
          type: [boolean, 'null']
        coarse_to_fine:
          description: |
            The coarse-to-fine stage (`params.coarse`): `false` trains the job's own dome from
            the first epoch (the default schedule without it is about twice as slow, with the
            same fit); `true` adds the default's stage to any preset (the first three quarters
            of the epochs at half the frequency, at most 8), where the job is large enough for
            it. Absent or `null`: the preset's (the default has it, `paper` does not).
          type: [boolean, 'null']
        remesh:
          description: |
            The remeshing stage (work in progress, default off): `true` remeshes the refined
            dome with free connectivity at exactly the job's vertex budget (`10 f² + 2`, or
            `target_vertices`), each vertex keeping a point on the sphere so that `_SPHERE` stays
            a bijection. `mesh.glb`, `mesh.ply`, `mesh.obj`, the measures and the warnings are
            then of the remeshed mesh, `report.json` gains a `remesh` block, and the trained dome
            (vertex i is neuron i, the same connectivity for every job at one frequency) is kept
            as `dome.glb`; the paper's `Q`, `K`, `E` and `_LOG_M` stay the dome's.
          type: [boolean, 'null']
        callback_url:
          description: |
            Where to POST the job when it ends (a webhook, see `createJob`'s `jobFinished`
            callback): an absolute `http` or `https` URL, at most 2048 bytes, without user
            name, password or fragment, whose host resolves only to public addresses.
          type: [string, 'null']
          maxLength: 2048

    JobRequestEcho:
      description: The request as the server stored it, every field present (`null` where not given; `cloud_id` filled in for the one-shot form; `callback_url` is absent on jobs stored before webhooks).
      allOf:
        - $ref: '#/components/schemas/JobRequest'
        - required: [cloud_id, method, frequency, target_vertices, epochs, alpha, sigma, mapping, seed, preset, init_job_id, snapshot_every, cutoff, refine_iterations, conformal_map]

    Params:
      description: The resolved engine parameters the job runs with.
      type: object
      required: [frequency, train, refine]
      additionalProperties: false
      properties:
        frequency:
          type: integer
          minimum: 1
          maximum: 128
        train:
          type: object
          required: [method, mapping, epochs, alpha, sigma, seed, cutoff, snapshot_every]
          additionalProperties: false
          properties:
            method: {$ref: '#/components/schemas/Method'}
            mapping: {$ref: '#/components/schemas/Mapping'}
            epochs: {type: integer, minimum: 1}
            alpha: {$ref: '#/components/schemas/Pair'}
            sigma: {$ref: '#/components/schemas/Pair'}
            seed: {type: integer, minimum: 0}
            cutoff: {type: number, minimum: 0, exclusiveMaximum: 1}
            snapshot_every: {type: integer, minimum: 0}
            steps_per_neuron:
              description: |
                Each epoch visits at most this many points per neuron (the default's wrapping
                schedule: 2 in its one epoch; its sphere schedule: 320 over the run, so 4 in each of its 80 epochs, 10,248 points at f = 16; 20
                when a job asks for 16 epochs; a cloud no larger than that is visited whole).
                Absent (every point, every epoch) for the `paper` preset.
              type: integer
              minimum: 1
        refine:
          type: object
          required: [iterations, step, smoothing]
          additionalProperties: false
          properties:
            iterations: {type: integer, minimum: 0, maximum: 1000}
            step: {type: number, minimum: 0, maximum: 1}
            smoothing: {$ref: '#/components/schemas/Pair'}
            attract:
              description: "Shrink-wrapping, the fraction of the way each vertex moves along its normal to its nearest input point (the wrapping schedule's 0.5). Absent when 0."
              type: number
              minimum: 0
            keep_creases:
              description: "Present (and `true`) when folded edges are left where the data holds them instead of relaxed (the wrapping schedule: relaxing them pulls limbs' tips up the limbs)."
              type: boolean
            points_per_neuron:
              description: |
                The refine stage fits at most this many points per neuron, a seeded sample of
                the cloud (the default's wrapping schedule: 10, so 25,620 at f = 16; its sphere
                schedule: 40, so 102,480). Absent when it fits every point.
              type: integer
              minimum: 1
        conformal_map:
          description: Present (and `false`) only when the job turned the conformal map off.
          type: boolean
        wrap:
          description: |
            The wrapping stage (the default preset): the solid the cloud bounds on a lattice
            (`max_cells` along the longest side; points within `radius_spacings` sample spacings,
            at least `radius_cells` cells, are near; the outside is flooded from the border, then
            eroded back), its boundary mapped onto the sphere by conformalized mean-curvature flow
            (at most `flow_steps` steps of `tau`), the dome placed on it coarse to fine with about
            equal areas (`equalize_iterations` per level from frequency `equalize_coarsest`), and
            neuron i started at its place on that surface. The stage declines (and the job runs
            the default's sphere schedule) when that surface is not genus 0, its map folds, or the
            solid is thinner than `min_thickness_cells` and narrower on average than
            `min_mean_width_cells` (the scan's own shell: a hole let the flood in; a thin-walled
            vase is thin but wider than a shell, and is wrapped). When the surface has a handle (parts closer
            than the near radius, such as fingers, bridged), finer lattices are tried first, each a
            third finer, up to `handle_retry_cells` cells (0: none; default 171), while the near
            radius is above `radius_spacings` spacings and the finer shell does not tear (more
            handles, or thinner than `min_thickness_cells`). Absent when the job does not wrap.
          type: object
          additionalProperties: true
          properties:
            radius_spacings: {type: number}
            radius_cells: {type: number}
            erode_margin: {type: number}
            max_cells: {type: integer, minimum: 0}
            flow_steps: {type: integer, minimum: 0}
            tau: {type: number}
            roundness: {type: number}
            equalize_iterations: {type: integer, minimum: 0}
            equalize_coarsest: {type: integer, minimum: 0}
            equalize_flow_step: {type: integer, minimum: 0}
            equalize_flow_tau: {type: number}
            min_thickness_cells: {type: number}
            min_mean_width_cells: {type: number}
            handle_retry_cells: {type: integer, minimum: 0}
        coarse:
          description: |
            Coarse to fine: the schedule's first `epochs` run on a dome of this lower
            `frequency` (same α and σ curve; a quarter of the steps per epoch of a dome twice as
            fine as the coarse one, with α scaled to keep its sum), then carried onto the job's dome. The default schedule runs three
            quarters of its epochs at half the frequency, at most 8; absent for the `paper`
            preset and for jobs too small for it (frequency below 4 or a single epoch).
          type: object
          required: [frequency, epochs]
          additionalProperties: false
          properties:
            frequency: {type: integer, minimum: 1}
            epochs: {type: integer, minimum: 1}
        remesh:
          description: |
            The remeshing stage (the request's `remesh: true`): the refined dome remeshed with
            free connectivity for `iterations` iterations (each vertex's sphere point carried, the
            sphere map kept a bijection), ending at exactly `target_vertices` vertices (absent:
            the dome's `10 f² + 2`). Absent when the job keeps the dome as its mesh.
          type: object
          required: [iterations, relax, uncovered_spacings, uncovered_scale, points_per_vertex]
          additionalProperties: false
          properties:
            iterations: {type: integer, minimum: 0}
            relax: {type: number, minimum: 0, maximum: 1}
            uncovered_spacings: {type: number, minimum: 0}
            uncovered_scale: {type: number, minimum: 0}
            points_per_vertex: {type: integer, minimum: 0}
            target_vertices: {type: integer, minimum: 1}

    Progress:
      description: |
        The latest progress. `stage` is always there; the training figures appear with the
        first progress report (a stage change right after a restart may carry `stage` alone).
        `epoch` counts completed epochs; `fraction` is the share of all training steps done;
        `mean_winner_distance` is in the cloud's units; `eta_s` is `null` until it can be
        estimated. During the refine stage, `refine` counts its iterations.
      type: object
      required: [stage]
      additionalProperties: false
      properties:
        stage:
          type: string
          enum: [wrapping, training, refining, remeshing, measuring]
        epoch: {type: integer, minimum: 0}
        epochs: {type: integer, minimum: 1}
        fraction: {type: number, minimum: 0, maximum: 1}
        alpha: {type: number}
        sigma: {type: number}
        mean_winner_distance: {type: [number, 'null']}
        elapsed_s: {type: number, minimum: 0}
        eta_s: {type: [number, 'null']}
        refine:
          type: object
          required: [iteration, iterations]
          additionalProperties: false
          properties:
            iteration: {type: integer, minimum: 1}
            iterations: {type: integer, minimum: 1}

    JobError:
      description: |
        Why a job failed, as a problem document: `status` is 422 when the job's input or
        parameters were at fault and 500 when the server was; 507 (type
        `insufficient-storage`) when a snapshot or a result could not be written for lack of
        space, 503 (type `storage-unavailable`) when the data folder could not be written at
        all, or the blob store did not answer the job's read of its cloud for 10 minutes (a
        shorter outage only delays the job). A job never succeeds without all its artifacts: it fails, its unlisted files are
        removed, and the same job can be submitted again once space returns.
      type: object
      required: [type, title, status, detail]
      additionalProperties: false
      properties:
        type:
          type: string
          pattern: '^/problems/[a-z0-9-]+$'
        title: {type: string}
        status: {type: integer, enum: [422, 500, 503, 507]}
        detail: {type: string}

    Timing:
      type: object
      description: |
        Seconds in each stage: `wrap_s` the wrapping stage (0 where the job's schedule has
        none), `train_s` training with its coarse-to-fine epochs, `refine_s` the refine stage,
        `remesh_s` the remeshing stage (0 where the job has none),
        `measures_s` the measures, the mesh's own conformal sphere map and the warnings;
        `total_s` the whole run.
      required: [wrap_s, train_s, refine_s, remesh_s, measures_s, total_s, steps]
      additionalProperties: false
      properties:
        wrap_s: {type: number, minimum: 0}
        train_s: {type: number, minimum: 0}
        refine_s: {type: number, minimum: 0}
        remesh_s: {type: number, minimum: 0}
        measures_s: {type: number, minimum: 0}
        total_s: {type: number, minimum: 0}
        steps: {type: integer, minimum: 0}

    MaybeNumber:
      description: A number, or `null` where it is not finite.
      type: [number, 'null']

    Summary:
      description: Mean, median, 95th percentile and maximum of a per-element measure (`null` where not finite).
      type: object
      required: [mean, p50, p95, max]
      additionalProperties: false
      properties:
        mean: {$ref: '#/components/schemas/MaybeNumber'}
        p50: {$ref: '#/components/schemas/MaybeNumber'}
        p95: {$ref: '#/components/schemas/MaybeNumber'}
        max: {$ref: '#/components/schemas/MaybeNumber'}

    Warning:
      description: |
        Something the reconstruction did not capture. A client that needs a faithful mesh rejects
        a result with any warning (or with the codes it cares about). A warning is raised exactly
        when `value > threshold`; the codes are stable, the messages are for people:

        - `genus`: the cloud's own genus, estimated without the mesh (the Euler characteristic of
          a voxel closing of the cloud at twice its sample spacing; see the report's
          `cloud_topology`), is above 0: a sphere cannot be mapped onto the object without a web
          across its through-hole. `value` is the estimated genus, `threshold` 0.
        - `web`: more than 1% of the mesh's area (`fit.surface_to_cloud.far_area_share`) is
          farther than `fit.surface_to_cloud.far_distance` (0.5% of the cloud's bounding-box
          diagonal, or 2 sample spacings where that is more) from every input point: a membrane
          spans a concavity or a hole. `value` is the share, `threshold` 0.01.
        - `not_closed`: `value` edges are not shared by exactly two triangles (`threshold` 0).
        - `self_intersections`: `value` pairs of triangles intersect (`threshold` 0).
        - `folded_edges`: at `value` edges the two triangles face opposite ways (normals with
          dot < −0.5; `threshold` 0).
      type: object
      required: [code, message, value, threshold]
      additionalProperties: false
      properties:
        code:
          type: string
          enum: [genus, web, not_closed, self_intersections, folded_edges]
        message: {type: string}
        value:
          description: What was measured.
          type: number
        threshold:
          description: The limit `value` exceeded.
          type: number
      example: {code: web, message: 3.1% of the mesh area is more than 0.83% of the diagonal from the data, value: 0.031, threshold: 0.01}

    Warnings:
      description: Every warning raised, in the order `genus`, `web`, `not_closed`, `self_intersections`, `folded_edges`; empty when nothing is amiss.
      type: array
      maxItems: 5
      items: {$ref: '#/components/schemas/Warning'}

    JobResult:
      description: Summary of a succeeded job (the full measures are in `report.json`).
      type: object
      required: [Q_total, K_total, E_total, quasi_conformal_mean, angles_below_30_share, mean_abs_dev_from_60_deg, fit_two_sided_mean_rel, closed, genus, self_intersecting_pairs, timing]
      additionalProperties: false
      properties:
        Q_total: {$ref: '#/components/schemas/MaybeNumber'}
        K_total: {$ref: '#/components/schemas/MaybeNumber'}
        E_total: {$ref: '#/components/schemas/MaybeNumber'}
        quasi_conformal_mean: {$ref: '#/components/schemas/MaybeNumber'}
        angles_below_30_share: {$ref: '#/components/schemas/MaybeNumber'}
        mean_abs_dev_from_60_deg: {$ref: '#/components/schemas/MaybeNumber'}
        fit_two_sided_mean_rel: {$ref: '#/components/schemas/MaybeNumber'}
        closed: {type: boolean}
        genus:
          description: The mesh's genus (always 0 for a closed result; a sphere's mesh).
          type: [integer, 'null']
        self_intersecting_pairs: {type: integer, minimum: 0}
        wrapped:
          description: Whether the job started from the wrapping stage's placement (`false` where it declined or did not run; absent on jobs finished before it existed). `report.json`'s `wrap` says why.
          type: boolean
        input_surface:
          description: Only for a cloud sampled from an uploaded mesh.
          allOf: [{$ref: '#/components/schemas/SurfaceFit'}]
        fit_far_area_share:
          description: '`fit.surface_to_cloud.far_area_share` of the report: the share of the mesh area far from every input point.'
          allOf: [{$ref: '#/components/schemas/MaybeNumber'}]
        cloud_genus:
          description: The cloud's own genus as estimated without the mesh (`cloud_topology.genus` of the report); `null` for a degenerate cloud.
          type: [integer, 'null']
          minimum: 0
        warnings:
          description: Always present on results this version writes; absent (as are `fit_far_area_share` and `cloud_genus`) on results stored by versions before the warnings existed.
          allOf: [{$ref: '#/components/schemas/Warnings'}]
        conformal_map:
          description: |
            Summary of the mesh's own conformal sphere map (`conformal_map` of `report.json`);
            `null` when the job turned it off or the map could not be made; absent on results
            stored by versions before it existed.
          oneOf:
            - type: 'null'
            - type: object
              required: [quasi_conformal_mean, quasi_conformal_p95, angle_distortion_mean_deg, flipped_triangles]
              additionalProperties: false
              properties:
                quasi_conformal_mean: {$ref: '#/components/schemas/MaybeNumber'}
                quasi_conformal_p95: {$ref: '#/components/schemas/MaybeNumber'}
                angle_distortion_mean_deg: {$ref: '#/components/schemas/MaybeNumber'}
                flipped_triangles: {type: integer, minimum: 0}
        timing: {$ref: '#/components/schemas/Timing'}
        snapshot_error:
          description: Present when a snapshot could not be encoded (the job still succeeded); a snapshot that cannot be stored fails the job instead (`JobError`, 507 or 503).
          type: string

    ArtifactName:
      type: string
      pattern: '^((mesh|dome)\.glb|mesh\.(ply|obj)|report\.(json|svg)|snapshots/[1-9][0-9]*\.glb)$'

    Artifact:
      type: object
      required: [url, bytes, sha256, content_type]
      additionalProperties: false
      properties:
        url:
          type: string
          format: uri-reference
          pattern: '^/v1/jobs/[^/]+/((mesh|dome)\.glb|mesh\.(ply|obj)|report\.(json|svg)|snapshots/[1-9][0-9]*\.glb)$'
        bytes: {type: integer, minimum: 1}
        sha256: {type: string, pattern: '^[0-9a-f]{64}$'}
        content_type:
          type: string
          enum: [model/gltf-binary, application/x-ply, model/obj, application/json, image/svg+xml]

    Job:
      type: object
      required: [id, state, cloud_id, init_job_id, params, request, progress, error, result, cancel_requested, attempts, resumed_from_epoch, timings, artifacts, links]
      additionalProperties: false
      properties:
        id: {$ref: '#/components/schemas/Uuid'}
        state: {$ref: '#/components/schemas/JobState'}
        cloud_id: {type: string}
        init_job_id: {type: [string, 'null']}
        params: {$ref: '#/components/schemas/Params'}
        request: {$ref: '#/components/schemas/JobRequestEcho'}
        progress:
          oneOf:
            - type: 'null'
            - $ref: '#/components/schemas/Progress'
        error:
          description: Set when `state` is `failed`.
          oneOf:
            - type: 'null'
            - $ref: '#/components/schemas/JobError'
        result:
          description: Set when `state` is `succeeded`.
          oneOf:
            - type: 'null'
            - $ref: '#/components/schemas/JobResult'
        cancel_requested: {type: boolean}
        attempts:
          description: How many times a worker started it (more than 1 after a restart).
          type: integer
          minimum: 0
        resumed_from_epoch:
          description: The checkpoint epoch of the last resumption, if any.
          type: [integer, 'null']
          minimum: 0
        timings:
          type: object
          required: [created_at, started_at, finished_at]
          additionalProperties: false
          properties:
            created_at: {$ref: '#/components/schemas/Timestamp'}
            started_at:
              oneOf:
                - type: 'null'
                - $ref: '#/components/schemas/Timestamp'
            finished_at:
              oneOf:
                - type: 'null'
                - $ref: '#/components/schemas/Timestamp'
        artifacts:
          description: The files that exist so far, by name (snapshots appear while the job runs).
          type: object
          propertyNames: {$ref: '#/components/schemas/ArtifactName'}
          additionalProperties: {$ref: '#/components/schemas/Artifact'}
        links:
          type: object
          required: [self, events, cancel, deliveries]
          additionalProperties: false
          properties:
            self: {type: string, pattern: '^/v1/jobs/[^/]+$'}
            events: {type: string, pattern: '^/v1/jobs/[^/]+/events$'}
            cancel: {type: string, pattern: '^/v1/jobs/[^/]+/cancel$'}
            deliveries: {type: string, pattern: '^/v1/jobs/[^/]+/deliveries$'}
      allOf:
        - if: {properties: {state: {const: succeeded}}}
          then: {properties: {result: {type: object}}}
        - if: {properties: {state: {const: failed}}}
          then: {properties: {error: {type: object}}}
        - if: {properties: {state: {const: queued}}}
          then: {properties: {timings: {properties: {finished_at: {type: 'null'}}}}}

    Delivery:
      description: A job's webhook delivery (see `jobDeliveries`).
      type: object
      required: [id, event, url, state, created_at, next_attempt_at, finished_at, attempts]
      additionalProperties: false
      properties:
        id:
          description: The `webhook-id` header, the same on every attempt.
          type: string
          pattern: '^msg_[0-9a-f]{32}$'
        event:
          type: string
          enum: [job.succeeded, job.failed, job.cancelled]
        url:
          description: The callback URL as it is called (normalized).
          type: string
        state:
          description: '`pending` until a `2xx`; `failed` after `410 Gone` or 24 hours of retries.'
          type: string
          enum: [pending, delivered, failed]
        created_at:
          description: When the job ended and the delivery was stored.
          $ref: '#/components/schemas/Timestamp'
        next_attempt_at:
          description: When the next attempt is due (`pending` only).
          oneOf:
            - type: 'null'
            - $ref: '#/components/schemas/Timestamp'
        finished_at:
          description: When it was delivered or given up.
          oneOf:
            - type: 'null'
            - $ref: '#/components/schemas/Timestamp'
        attempts:
          type: array
          items: {$ref: '#/components/schemas/DeliveryAttempt'}
      allOf:
        - if: {properties: {state: {const: pending}}}
          then: {properties: {finished_at: {type: 'null'}}}
          else: {properties: {next_attempt_at: {type: 'null'}, finished_at: {type: string}}}

    DeliveryAttempt:
      type: object
      required: [n, at, duration_ms, status_code, error]
      additionalProperties: false
      properties:
        n: {type: integer, minimum: 1}
        at:
          description: When the attempt started.
          $ref: '#/components/schemas/Timestamp'
        duration_ms: {type: integer, minimum: 0}
        status_code:
          description: The receiver's status; `null` when no answer came.
          type: [integer, 'null']
          minimum: 100
          maximum: 599
        error:
          description: 'Why no status came (`timed out after 10 s`, `refused: 10.0.0.2 is a private address`, `cannot connect: …`); `null` with a status.'
          type: [string, 'null']

    DeliveryList:
      type: object
      required: [items]
      additionalProperties: false
      properties:
        items:
          type: array
          items: {$ref: '#/components/schemas/Delivery'}

    Usage:
      description: What one key (owner) holds, its limits, and its request rate's state.
      type: object
      required: [owner, jobs, active_jobs, clouds, stored_bytes, limits, rate_limit]
      additionalProperties: false
      properties:
        owner:
          description: The caller's owner id (`anonymous` without keys, else 32 hex digits of the SHA-256 of its key), as the server's log names it.
          type: string
          pattern: '^(anonymous|[0-9a-f]{32})$'
        jobs:
          description: The key's jobs in each state.
          type: object
          required: [queued, running, succeeded, failed, cancelled]
          additionalProperties: false
          properties:
            queued: {type: integer, minimum: 0}
            running: {type: integer, minimum: 0}
            succeeded: {type: integer, minimum: 0}
            failed: {type: integer, minimum: 0}
            cancelled: {type: integer, minimum: 0}
        active_jobs:
          description: Queued and running, what `max_queued_per_owner` counts.
          type: integer
          minimum: 0
        clouds:
          description: The key's clouds.
          type: integer
          minimum: 0
        stored_bytes:
          description: What `max_stored_bytes_per_owner` counts, in bytes.
          type: object
          required: [clouds, artifacts, total]
          additionalProperties: false
          properties:
            clouds:
              description: The clouds' upload sizes (a blob shared with another key's identical upload counts for each key).
              type: integer
              minimum: 0
            artifacts:
              description: The jobs' listed artifacts (meshes, reports, snapshots).
              type: integer
              minimum: 0
            total:
              type: integer
              minimum: 0
        limits:
          description: The server's limits for each key; `null`, no such limit.
          type: object
          required: [max_queued_per_owner, max_stored_bytes_per_owner, queue_capacity, rate_limit]
          additionalProperties: false
          properties:
            max_queued_per_owner: {type: [integer, 'null'], minimum: 1}
            max_stored_bytes_per_owner: {type: [integer, 'null'], minimum: 1}
            queue_capacity:
              description: Queued jobs of all keys together before `queue-full`.
              type: integer
              minimum: 0
            rate_limit:
              oneOf:
                - type: 'null'
                - type: object
                  required: [per_second, burst, policy]
                  additionalProperties: false
                  properties:
                    per_second: {type: number, exclusiveMinimum: 0}
                    burst: {type: integer, minimum: 1}
                    policy:
                      description: The `RateLimit-Policy` field.
                      type: string
        rate_limit:
          description: The key's token bucket after this request (the `RateLimit` field's `r` and `t`); `null` without a rate limit.
          oneOf:
            - type: 'null'
            - type: object
              required: [remaining, reset_s]
              additionalProperties: false
              properties:
                remaining: {type: integer, minimum: 0}
                reset_s: {type: integer, minimum: 0}

    JobList:
      type: object
      required: [items, next_cursor]
      additionalProperties: false
      properties:
        items:
          type: array
          maxItems: 100
          items: {$ref: '#/components/schemas/Job'}
        next_cursor:
          description: '`cursor` for the next page; `null` on the last page.'
          type: [string, 'null']
          pattern: '^[1-9][0-9]*$'

    StateEvent:
      description: Data of the `state` event.
      type: object
      required: [state]
      additionalProperties: false
      properties:
        state: {$ref: '#/components/schemas/JobState'}
        attempt:
          description: With `running`.
          type: integer
          minimum: 1
        reason:
          description: With `queued` after a restart or a shutdown.
          type: string
        result:
          description: With `succeeded`.
          $ref: '#/components/schemas/JobResult'
        error:
          description: With `failed`.
          $ref: '#/components/schemas/JobError'
      allOf:
        - if: {properties: {state: {const: running}}}
          then: {required: [attempt]}
        - if: {properties: {state: {const: succeeded}}}
          then: {required: [result]}
        - if: {properties: {state: {const: failed}}}
          then: {required: [error]}
    SnapshotEvent:
      description: Data of the `snapshot` event.
      type: object
      required: [epoch, url]
      additionalProperties: false
      properties:
        epoch: {type: integer, minimum: 1}
        url: {type: string, pattern: '^/v1/jobs/[^/]+/snapshots/[1-9][0-9]*\.glb$'}
    ResumedEvent:
      description: Data of the `resumed` event.
      type: object
      required: [epoch]
      additionalProperties: false
      properties:
        epoch: {type: integer, minimum: 0}

    Readiness:
      type: object
      required: [database, workers, storage, shutting_down]
      additionalProperties: false
      properties:
        database: {type: boolean}
        workers: {type: boolean}
        storage:
          description: The data folder took a 4 KiB write with fsync just now (false when the disk is full, read-only or gone).
          type: boolean
        shutting_down: {type: boolean}

    Report:
      description: The run report (SPEC §6). Only the top level and `params`, `timing`, `topology`, `fit.surface_to_cloud`, `cloud_topology`, `conformal_map` and `warnings` are pinned down here.
      type: object
      required: [params, paper, distortion, angles, fit, topology, cloud_topology, conformal_map, warnings, timing, input, normalization, generator]
      additionalProperties: false
      properties:
        params:
          description: "The parameters that ran. Where the default's wrapping stage declined, its sphere schedule (no `wrap`)."
          allOf:
            - $ref: '#/components/schemas/Params'
        remesh:
          description: |
            What the remeshing stage did, present only where it ran (`remesh: true`): its
            iterations and those undone (they made triangles intersect), the splits, collapses
            and flips, the operations refused by reason (`sphere`: a spherical triangle would
            not have stayed positive, the map's bijection; `link`, `normal`, `length`), the
            final vertex and face counts against `target_vertices`, the edge lengths' spread
            (coefficient of variation, 5th and 95th percentiles over the mean), `|Σ spherical
            areas − 4π|` and its time. The other blocks are then of the remeshed mesh, except
            `paper`, which is the dome's.
          type: object
          required: [iterations, splits, collapses, flips, refused, undone, vertices, faces, target_vertices, edge_length_cv, edge_length_p5_rel, edge_length_p95_rel, sphere_area_error, time_s]
          additionalProperties: false
          properties:
            iterations: {type: integer, minimum: 0}
            splits: {type: integer, minimum: 0}
            collapses: {type: integer, minimum: 0}
            flips: {type: integer, minimum: 0}
            refused:
              type: object
              required: [sphere, link, normal, length]
              additionalProperties: false
              properties:
                sphere: {type: integer, minimum: 0}
                link: {type: integer, minimum: 0}
                normal: {type: integer, minimum: 0}
                length: {type: integer, minimum: 0}
            undone: {type: integer, minimum: 0}
            vertices: {type: integer, minimum: 4}
            faces: {type: integer, minimum: 4}
            target_vertices: {type: integer, minimum: 4}
            edge_length_cv: {type: number, minimum: 0}
            edge_length_p5_rel: {type: number, minimum: 0}
            edge_length_p95_rel: {type: number, minimum: 0}
            sphere_area_error: {type: number, minimum: 0}
            time_s: {type: number, minimum: 0}
        wrap:
          description: |
            What the wrapping stage found (`null` when the job did not wrap; absent in reports
            made before it existed). `used`: the job started from its placement; `false` means
            it declined and the sphere schedule ran: `surface_genus` is not 0, `flipped` > 0
            (its sphere map folds), or `thickness_cells` is under the parameters'
            `min_thickness_cells` and `mean_width_cells` (twice the solid's volume over its area,
            in cells; absent in older reports) under `min_mean_width_cells` (a hole in the scan let
            the flood inside). `spacing`, `radius`
            and `cell` are in normalized units; `lattice` is the lattice's size and
            `surface_vertices` the closed surface's vertex count. `handle_retries`: the finer
            lattices tried because the surface had a handle (absent in older reports); the other
            fields are those of the surface wrapped or, where none was genus 0, of the first.
          oneOf:
            - type: 'null'
            - type: object
              required: [used, spacing, radius, cell, lattice, surface_vertices, surface_genus, thickness_cells, flipped, dome_flipped]
              additionalProperties: false
              properties:
                used: {type: boolean}
                spacing: {type: number, minimum: 0}
                radius: {type: number, minimum: 0}
                cell: {type: number, minimum: 0}
                lattice:
                  type: array
                  minItems: 3
                  maxItems: 3
                  items: {type: integer, minimum: 0}
                surface_vertices: {type: integer, minimum: 0}
                surface_genus: {type: integer}
                thickness_cells: {type: number, minimum: 0}
                mean_width_cells: {type: number, minimum: 0}
                flipped: {type: integer, minimum: 0}
                dome_flipped: {type: integer, minimum: 0}
                handle_retries: {type: integer, minimum: 0}
        paper:
          type: object
          required: [Q_total, K_total, E_total, alpha, sigma, outside_fan_share, units]
        distortion:
          type: object
          required: [quasi_conformal, log_area_ratio, degenerate_triangles]
        angles:
          type: object
          required: [histogram_5deg, below_30_share, min_deg, mean_abs_dev_from_60_deg, angle_distortion_deg, units]
        fit:
          type: object
          required: [cloud_to_mesh, mesh_to_cloud, two_sided_mean_rel, surface_to_cloud, bbox_diagonal]
          properties:
            surface_to_cloud:
              description: |
                The worst region of the fit: the mesh *surface* (4 fixed barycentric samples per
                triangle, the centroid and the midpoints between it and each corner, each standing
                for a quarter of its triangle's area) to the nearest input point. Distances in the
                cloud's units, `*_rel` divided by the bounding-box diagonal.
              type: object
              required: [p99, max, p99_rel, max_rel, far_area_share, far_distance, far_distance_rel, sample_spacing, samples_per_triangle]
              additionalProperties: false
              properties:
                p99: {description: Area-weighted 99th percentile of the samples' distances., type: number, minimum: 0}
                max: {description: Largest distance over the samples and the vertices., type: number, minimum: 0}
                p99_rel: {type: number, minimum: 0}
                max_rel: {type: number, minimum: 0}
                far_area_share: {description: Share of the mesh area farther than `far_distance` from every input point (the `web` warning above 0.01)., type: number, minimum: 0, maximum: 1}
                far_distance: {description: 'The larger of 0.5% of the diagonal and 2 × `sample_spacing` (a perfect mesh on a uniform sample has about exp(−π (r/s)²) of its area farther than r from every sample: 1.6% at 0.5% of the diagonal on Igea with 50k points, 0.001% at 2 s).', type: number, minimum: 0}
                far_distance_rel: {type: number, minimum: 0}
                sample_spacing: {description: The cloud's sample spacing s (twice the median nearest-neighbour distance)., type: number, minimum: 0}
                samples_per_triangle: {type: integer, const: 4}
        topology:
          type: object
          required: [vertices, edges, faces, euler_characteristic, closed, boundary_edges, genus, self_intersecting_pairs, folded_edges]
          properties:
            vertices: {type: integer, minimum: 12}
            edges: {type: integer}
            faces: {type: integer}
            euler_characteristic: {type: integer}
            closed: {type: boolean}
            boundary_edges: {description: Edges not shared by exactly two triangles (0 when closed)., type: integer, minimum: 0}
            genus: {type: [integer, 'null']}
            self_intersecting_pairs: {type: integer, minimum: 0}
            folded_edges: {type: integer, minimum: 0}
        cloud_topology:
          description: |
            The cloud's own topology, estimated without the mesh (`src/engine/cloud/topology.rs`):
            voxels of side `voxel_size` = 2 sample spacings (at most 200 along the longest side)
            hold the points (a voxel whose 3×3×3 neighbourhood has fewer than 4 points is dropped
            as an outlier), are dilated by one voxel into a shell, closed by 2 more voxels (small
            scan holes close), filled (everything the outside cannot reach) and eroded back; the
            solid's Euler characteristic χ and its 26-connected components b0 give `genus` =
            b0 − χ. Limits: a through-hole narrower than about 6 voxels is closed and not seen;
            parts closer than that are bridged and count as a handle; an open scan with two or
            more holes wider than that counts as genus ≥ 1 (one big hole, like the bunny's base,
            does not).
          type: object
          required: [genus, components, euler_characteristic, sample_spacing, voxel_size, grid, method]
          additionalProperties: false
          properties:
            genus: {type: [integer, 'null'], minimum: 0}
            components: {type: integer, minimum: 0}
            euler_characteristic: {type: integer}
            sample_spacing: {type: number, minimum: 0}
            voxel_size: {type: number, minimum: 0}
            grid:
              type: array
              items: {type: integer, minimum: 0}
              minItems: 3
              maxItems: 3
            method: {type: string}
        conformal_map:
          description: |
            The finished mesh's own conformal sphere map (`_SPHERE_CONFORMAL` in `mesh.glb`;
            README "Two sphere maps"); `null` when the job turned it off (`conformal_map: false`)
            or the map could not be made. `start` is `linear` when the descent started from the
            cotangent dipole map and `dome` when that map folded and the dome map (`_SPHERE`)
            was the start. `quasi_conformal` is s1/s2 per triangle (mesh onto its chord
            triangle on the sphere), `angle_distortion_deg` |θ_mesh − θ_sphere| per corner,
            `log_area_ratio` the log of each triangle's share of the mesh's area over its share
            of the sphere's; `flipped_triangles` counts triangles wound clockwise on the sphere
            (0: the map is a bijection).
          oneOf:
            - type: 'null'
            - type: object
              required: [method, start, quasi_conformal, angle_distortion_deg, log_area_ratio, flipped_triangles, time_s]
              additionalProperties: false
              properties:
                method: {type: string}
                start: {type: string, enum: [linear, dome]}
                quasi_conformal: {$ref: '#/components/schemas/Summary'}
                angle_distortion_deg: {$ref: '#/components/schemas/Summary'}
                log_area_ratio: {$ref: '#/components/schemas/Summary'}
                flipped_triangles: {type: integer, minimum: 0}
                time_s: {type: number, minimum: 0}
        warnings: {$ref: '#/components/schemas/Warnings'}
        timing: {$ref: '#/components/schemas/Timing'}
        input:
          type: object
          required: [name, format, points, bbox_min, bbox_max]
          properties:
            mesh:
              description: For a cloud sampled from an uploaded mesh.
              allOf: [{$ref: '#/components/schemas/MeshSource'}]
            surface_fit:
              description: For a cloud sampled from an uploaded mesh.
              allOf: [{$ref: '#/components/schemas/SurfaceFit'}]
        normalization:
          type: object
          required: [centroid, scale]
        generator:
          type: string
          pattern: '^cssm '
