# syntax=docker/dockerfile:1.7
# facedit: the editing service and the `facedit` batch CLI in one slim, non-root image that
# carries the default model bundle. Build from the repository root:
#   docker build -f docker/Dockerfile -t facedit:dev .
# See docker/README.md. Configuration is by environment (FACEDIT_*; `facedit-service --help`).

ARG RUST_VERSION=1.95
ARG DEBIAN_RELEASE=trixie

# ---- build: the workspace's release binaries --------------------------------------------------
FROM rust:${RUST_VERSION}-slim-${DEBIAN_RELEASE} AS build
WORKDIR /src
# Only what cargo needs: the workspace manifests, the lock file and the three member crates.
COPY Cargo.toml Cargo.lock ./
COPY proto/ proto/
COPY service/ service/
COPY tests/ tests/
# Cache mounts keep the registry and the target directory between builds (BuildKit);
# --locked builds exactly the committed Cargo.lock.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked -p facedit-service --bins \
    && install -D -m 0755 -t /out target/release/facedit-service target/release/facedit

# ---- runtime: Debian slim, no compiler, no shell tools needed at run time ---------------------
FROM debian:${DEBIAN_RELEASE}-slim AS runtime
ARG UID=10001
# A fixed numeric uid, so Kubernetes' runAsNonRoot can verify it without reading /etc/passwd.
RUN groupadd --system --gid "${UID}" facedit \
    && useradd --system --uid "${UID}" --gid facedit --no-create-home \
       --home-dir /nonexistent --shell /usr/sbin/nologin facedit
COPY --from=build /out/facedit-service /out/facedit /usr/local/bin/
# The committed default bundle (models/BUNDLE.md); mount another over it to change models.
COPY models/default/ /opt/facedit/bundle/
# The web editor's files, served from disk by the service at /.
COPY service/static/ /opt/facedit/static/

ENV FACEDIT_BIND=0.0.0.0:8080 \
    FACEDIT_BUNDLE=/opt/facedit/bundle \
    FACEDIT_STATIC_DIR=/opt/facedit/static \
    FACEDIT_LOG_JSON=true \
    RUST_LOG=info

USER ${UID}:${UID}
EXPOSE 8080
STOPSIGNAL SIGTERM
# `facedit health` GETs /readyz on the port of FACEDIT_BIND (the image has no curl).
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s --retries=3 \
    CMD ["/usr/local/bin/facedit", "health"]
CMD ["/usr/local/bin/facedit-service"]
