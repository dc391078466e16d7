# Production: own namespace, pinned image, more replicas and resources, API keys from a Secret,
# ingress only from the ingress controller and Prometheus.
#   kubectl apply -k k8s/overlays/production
# Patches are strategic-merge patches only (tests/deploy renders them offline the same way).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: facedit
resources:
  - namespace.yaml
  - ../../base
images:
  - name: facedit
    newName: registry.example.com/studio/facedit
    newTag: "0.1.0"
patches:
  - path: deployment-patch.yaml
  - path: configmap-patch.yaml
  - path: hpa-patch.yaml
  - path: networkpolicy-patch.yaml
