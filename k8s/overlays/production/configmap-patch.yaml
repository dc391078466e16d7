apiVersion: v1
kind: ConfigMap
metadata:
  name: facedit-config
data:
  # Four inference slots: equal to the production CPU limit.
  FACEDIT_INFERENCE_CONCURRENCY: "4"
  FACEDIT_MAX_SESSIONS: "128"
  # 2 Gi memory limit: ~1.1 GiB of sessions at worst (see the base ConfigMap), the rest for four
  # inference slots' requests.
  FACEDIT_SESSION_FRAMES_BUDGET: "400000"
