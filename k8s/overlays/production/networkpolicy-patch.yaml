# Replaces the base's "anyone on the HTTP port" with the ingress controller's and the monitoring
# namespace's pods (label your namespaces accordingly), plus this namespace's own pods.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: facedit
spec:
  ingress:
    - from:
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: ingress-nginx
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: monitoring
        - podSelector: {}
      ports:
        - port: http
          protocol: TCP
