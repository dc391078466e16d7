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
  FACEDIT_SESSION_MESSAGES_PER_SEC: "100"
  # WebSocket drain on shutdown; terminationGracePeriodSeconds (60) must stay above
  # preStop (5) + FACEDIT_REQUEST_TIMEOUT_SECS (30) + this.
  FACEDIT_SHUTDOWN_GRACE_SECS: "10"
