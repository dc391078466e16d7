# Voluntary disruptions (node drains, upgrades) take one pod at a time.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: facedit
  labels:
    app.kubernetes.io/name: facedit
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: facedit
      app.kubernetes.io/component: server
