# Cluster-internal HTTP + WebSocket endpoint. Sessions live in their connection, so no affinity.
apiVersion: v1
kind: Service
metadata:
  name: facedit
  labels:
    app.kubernetes.io/name: facedit
    app.kubernetes.io/component: server
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: facedit
    app.kubernetes.io/component: server
  ports:
    - name: http
      port: 80
      targetPort: http
      protocol: TCP
