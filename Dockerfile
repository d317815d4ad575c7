# The cssm service: multi-stage build, non-root user, a volume for the data folder, a health check.
#   docker build -t cssm .
#   docker run -p 8080:8080 -v cssm-data:/data cssm
FROM rust:1-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src src
COPY migrations migrations
COPY tools tools
# The web page's files are embedded in the binary (src/service/web.rs).
COPY web web
# Cargo.toml declares the soak as a [[test]] target; cargo checks that its file exists even
# when it builds only the binary.
COPY tests/soak.rs tests/soak.rs
RUN cargo build --release --locked --bin cssm

FROM debian:bookworm-slim
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates curl \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --home-dir /data --shell /usr/sbin/nologin cssm \
 && mkdir -p /data && chown cssm:cssm /data
COPY --from=build /src/target/release/cssm /usr/local/bin/cssm
USER cssm
ENV CSSM_ADDR=0.0.0.0:8080 \
    CSSM_DATA_DIR=/data \
    CSSM_LOG_JSON=true
VOLUME ["/data"]
EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=3s --start-period=10s --retries=3 \
  CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
STOPSIGNAL SIGTERM
ENTRYPOINT ["cssm"]
CMD ["serve"]
