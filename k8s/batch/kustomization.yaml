# Farm batch: clean a take library with N pods of an Indexed Job (see k8s/README.md).
#   kubectl apply -k k8s/batch
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - pvc.yaml
  - job-clean.yaml
  - networkpolicy.yaml
