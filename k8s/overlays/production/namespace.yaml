apiVersion: v1
kind: Namespace
metadata:
  name: facedit
  labels:
    app.kubernetes.io/name: facedit
    pod-security.kubernetes.io/enforce: restricted
