# Batch pods run the pipeline in-process: nothing comes in, nothing goes out. For --server mode,
# allow egress to the service pods and DNS instead (k8s/README.md).
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: facedit-batch
  labels:
    app.kubernetes.io/name: facedit
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: facedit
      app.kubernetes.io/component: batch
  policyTypes: ["Ingress", "Egress"]
  ingress: []
  egress: []
