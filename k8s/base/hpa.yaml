# Scales on CPU (inference is CPU-bound) and on open WebSocket sessions per pod. The second
# metric is the service's Prometheus gauge facedit_active_sessions, served through the custom
# metrics API: it needs prometheus-adapter (or KEDA) with the rule in k8s/README.md. Without an
# adapter the HPA still scales on CPU and reports the sessions metric as unavailable.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: facedit
  labels:
    app.kubernetes.io/name: facedit
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: facedit
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
    - type: Pods
      pods:
        metric:
          name: facedit_active_sessions
        target:
          type: AverageValue
          # Half of FACEDIT_MAX_SESSIONS (64): room for a burst before sessions are refused.
          averageValue: "32"
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 0
      policies:
        - type: Pods
          value: 4
          periodSeconds: 60
    # Scaling down closes the sessions of the removed pods (Close 1001; clients reconnect):
    # slowly, and never more than a quarter of the pods a minute.
    scaleDown:
      stabilizationWindowSeconds: 300
      policies:
        - type: Percent
          value: 25
          periodSeconds: 60
