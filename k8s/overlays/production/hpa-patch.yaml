apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: facedit
spec:
  minReplicas: 3
  maxReplicas: 30
