# Local run of the facedit image: `docker compose -f docker/compose.yaml up --build`.
# The service answers on http://127.0.0.1:8080 (see docker/README.md); the `batch` profile cleans
# a take library with the CLI: TAKES=/path/to/takes OUT=/path/to/out \
#   docker compose -f docker/compose.yaml --profile batch run --rm batch
name: facedit

x-hardening: &hardening
  image: facedit:dev
  read_only: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  user: "10001:10001"

services:
  facedit:
    <<: *hardening
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "127.0.0.1:8080:8080"
    environment:
      FACEDIT_BIND: "0.0.0.0:8080"
      FACEDIT_MAX_SESSIONS: "64"
      FACEDIT_SHUTDOWN_GRACE_SECS: "10"
      FACEDIT_LOG_JSON: "true"
      RUST_LOG: "info"
    # Above the service's drain: in-flight requests (FACEDIT_REQUEST_TIMEOUT_SECS, 30) plus
    # WebSocket sessions (FACEDIT_SHUTDOWN_GRACE_SECS).
    stop_grace_period: 60s
    restart: unless-stopped

  batch:
    <<: *hardening
    profiles: ["batch"]
    command: ["/usr/local/bin/facedit", "clean", "/takes", "--output", "/out", "--jobs", "4"]
    environment:
      FACEDIT_LOG_JSON: "true"
    volumes:
      - "${TAKES:-./takes}:/takes:ro"
      - "${OUT:-./out}:/out"
