apiVersion: v1
kind: ConfigMap
metadata:
  name: facedit-config
data:
  # Four inference slots: equal to the production CPU limit.
  FACEDIT_INFERENCE_CONCURRENCY: "4"
  FACEDIT_MAX_SESSIONS: "128"
