# Only the HTTP port comes in (clients, ingress controller, Prometheus, batch pods in --server
# mode; kubelet probes are not subject to policies), and nothing goes out: the bundle is in the
# image and the service calls nothing. The production overlay narrows who may come in.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: facedit
  labels:
    app.kubernetes.io/name: facedit
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: facedit
      app.kubernetes.io/component: server
  policyTypes: ["Ingress", "Egress"]
  ingress:
    - ports:
        - port: http
          protocol: TCP
  egress: []
