# The service talks to no Kubernetes API: its own account, without a mounted token.
apiVersion: v1
kind: ServiceAccount
metadata:
  name: facedit
  labels:
    app.kubernetes.io/name: facedit
automountServiceAccountToken: false
