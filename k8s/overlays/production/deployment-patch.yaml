# API-key auth (issue 5): the service reads its hashed keys from FACEDIT_API_KEYS_FILE, mounted
# from the Secret facedit-api-keys that the operator creates (k8s/README.md). Bigger pods, spread
# over zones.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: facedit
spec:
  template:
    spec:
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: topology.kubernetes.io/zone
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: facedit
              app.kubernetes.io/component: server
      containers:
        - name: facedit
          imagePullPolicy: Always
          env:
            - name: FACEDIT_API_KEYS_FILE
              value: /etc/facedit/api-keys/keys
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              cpu: "4"
              memory: 2Gi
          volumeMounts:
            - name: api-keys
              mountPath: /etc/facedit/api-keys
              readOnly: true
      volumes:
        - name: api-keys
          secret:
            secretName: facedit-api-keys
            defaultMode: 0440
