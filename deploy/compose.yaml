# A cssm cluster on one machine, to try cluster mode or to start a deployment from:
# PostgreSQL, an S3-compatible store (MinIO), two API nodes, two workers and a load balancer
# (nginx) in front of the API nodes. From the repository's root:
#
#   docker compose -f deploy/compose.yaml up --build
#   curl -s -X POST --data-binary @cloud.ply http://127.0.0.1:8080/v1/clouds
#
# README "Running a cluster" says what each part does and what to change for real use (the
# passwords below, API keys, TLS in front of the balancer). tests/cli.rs checks that every
# `--flag` and `CSSM_*` variable given to cssm here is one `cssm serve --help` knows.

name: cssm

x-cssm: &cssm
  build:
    context: ..
    dockerfile: Dockerfile
  image: cssm:local
  restart: unless-stopped
  depends_on:
    postgres:
      condition: service_healthy
    bucket:
      condition: service_completed_successfully
  environment:
    CSSM_DATABASE_URL: postgres://cssm:cssm-change-me@postgres:5432/cssm
    CSSM_BLOB_STORE: s3://cssm/blobs
    CSSM_LOG_JSON: "true"
    # The S3 client's settings (the standard AWS_* variables); the endpoint points it at
    # MinIO instead of AWS, over plain HTTP inside the compose network.
    AWS_ACCESS_KEY_ID: cssm
    AWS_SECRET_ACCESS_KEY: cssm-change-me
    AWS_REGION: us-east-1
    AWS_ENDPOINT_URL: http://minio:9000
    AWS_ALLOW_HTTP: "true"

services:
  postgres:
    image: postgres:16
    restart: unless-stopped
    environment:
      POSTGRES_USER: cssm
      POSTGRES_PASSWORD: cssm-change-me
      POSTGRES_DB: cssm
    volumes:
      - postgres:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "cssm", "-d", "cssm"]
      interval: 2s
      timeout: 3s
      retries: 30

  # Pinned (never `latest`: an upgrade is a choice): MinIO's last community images, on quay.io.
  minio:
    image: quay.io/minio/minio:RELEASE.2025-09-07T16-13-09Z
    restart: unless-stopped
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: cssm
      MINIO_ROOT_PASSWORD: cssm-change-me
    volumes:
      - minio:/data
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 2s
      timeout: 3s
      retries: 30

  # Creates the bucket once (cssm expects it to exist), then exits.
  bucket:
    image: quay.io/minio/mc:RELEASE.2025-08-13T08-35-41Z
    depends_on:
      minio:
        condition: service_healthy
    entrypoint: ["/bin/sh", "-c"]
    command:
      - mc alias set local http://minio:9000 cssm cssm-change-me && mc mb --ignore-existing local/cssm

  # The API nodes: the HTTP API and the event streams; they run no jobs. Any of them serves
  # any job's events (stored in PostgreSQL, announced with NOTIFY), so the balancer may
  # send a client anywhere, and a client that reconnects with Last-Event-ID misses nothing.
  api-1:
    <<: *cssm
    command: ["serve", "--role", "api", "--node-id", "api-1", "--addr", "0.0.0.0:8080"]
  api-2:
    <<: *cssm
    command: ["serve", "--role", "api", "--node-id", "api-2", "--addr", "0.0.0.0:8080"]

  # The workers: claim queued jobs, run them, heartbeat their leases; each serves only
  # /healthz, /readyz and /metrics.
  worker-1:
    <<: *cssm
    command:
      - serve
      - --role
      - worker
      - --node-id
      - worker-1
      - --addr
      - 0.0.0.0:8080
      - --workers
      - "2"
      - --lease-seconds
      - "30"
      - --heartbeat-seconds
      - "5"
  worker-2:
    <<: *cssm
    command:
      - serve
      - --role
      - worker
      - --node-id
      - worker-2
      - --addr
      - 0.0.0.0:8080
      - --workers
      - "2"
      - --lease-seconds
      - "30"
      - --heartbeat-seconds
      - "5"

  lb:
    image: nginx:1.27-alpine
    restart: unless-stopped
    depends_on:
      - api-1
      - api-2
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - ./nginx.conf:/etc/nginx/nginx.conf:ro

volumes:
  postgres:
  minio:
