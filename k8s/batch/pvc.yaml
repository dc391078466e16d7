# The take library (read by every pod) and the output tree (written by every pod, each its own
# shard of files). Both must be shared between nodes: ReadOnlyMany / ReadWriteMany storage such as
# NFS or a CSI file share. Replace with your existing claims by name if the library already lives
# on one.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: facedit-takes
  labels:
    app.kubernetes.io/name: facedit
    app.kubernetes.io/component: batch
spec:
  accessModes: ["ReadOnlyMany"]
  resources:
    requests:
      storage: 50Gi
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: facedit-output
  labels:
    app.kubernetes.io/name: facedit
    app.kubernetes.io/component: batch
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 50Gi
