# Service configuration as environment (every variable is documented in `facedit-service --help`).
apiVersion: v1
kind: ConfigMap
metadata:
  name: facedit-config
  labels:
    app.kubernetes.io/name: facedit
data:
  FACEDIT_BIND: "0.0.0.0:8080"
  FACEDIT_BUNDLE: "/opt/facedit/bundle"
  FACEDIT_STATIC_DIR: "/opt/facedit/static"
  FACEDIT_LOG_JSON: "true"
  RUST_LOG: "info"
  # Inference slots per pod: keep equal to the container's CPU limit.
  FACEDIT_INFERENCE_CONCURRENCY: "2"
  FACEDIT_QUEUE_TIMEOUT_MS: "1000"
  FACEDIT_REQUEST_TIMEOUT_SECS: "30"
  FACEDIT_MAX_SESSIONS: "64"
  # Frames all open sessions may hold: at worst ~2.9 KiB each (edited end to end, opened from
  # CSV; `facedit-service --help`), so 200 000 bound sessions to ~0.55 GiB and leave the rest of
  # the container's 1 Gi memory limit to the networks and the REST requests in flight. The
  # service's own default (600 000, up to 1.7 GiB) would let sessions alone pass the limit and
  # get the pod OOM-killed, every session on it lost. Keep it in step with the memory limit.
  FACEDIT_SESSION_FRAMES_BUDGET: "200000"
  FACEDIT_SESSION_MESSAGES_PER_SEC: "100"
  # WebSocket drain on shutdown; terminationGracePeriodSeconds (60) must stay above
  # preStop (5) + FACEDIT_REQUEST_TIMEOUT_SECS (30) + this.
  FACEDIT_SHUTDOWN_GRACE_SECS: "10"
