# `facedit clean` over a take library, split across N pods: pod i runs --shard i/N (the takes
# whose path hashes to i). Outputs are written atomically and a re-run skips the ones
# already complete and made from their take as it is, so a retried pod (or a re-applied Job) resumes
# without losing or duplicating work. N = completions = parallelism = FACEDIT_SHARDS.
apiVersion: batch/v1
kind: Job
metadata:
  name: facedit-clean
  labels:
    app.kubernetes.io/name: facedit
    app.kubernetes.io/component: batch
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  # Each shard may be retried twice (facedit exits 1 when a take failed; the retry redoes only
  # the failed takes; 3 when the service was down, at start or mid-batch, and the retry resumes).
  # A usage error or a refused API key (exit 2) will not fix itself: that shard fails at once.
  backoffLimitPerIndex: 2
  podFailurePolicy:
    rules:
      - action: FailIndex
        onExitCodes:
          containerName: facedit
          operator: In
          values: [2]
      - action: Ignore
        onPodConditions:
          - type: DisruptionTarget
            status: "True"
  ttlSecondsAfterFinished: 86400
  template:
    metadata:
      labels:
        app.kubernetes.io/name: facedit
        app.kubernetes.io/component: batch
    spec:
      restartPolicy: Never
      # On SIGTERM facedit finishes the takes in flight, prints its summary and exits 143. In
      # process a take takes well under a second; with --server a request is answered within
      # the service's request timeout (30 s), so 60 s leaves the summary time to be written.
      terminationGracePeriodSeconds: 60
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: facedit
          image: facedit:latest
          imagePullPolicy: IfNotPresent
          command: ["/usr/local/bin/facedit"]
          # $(VAR) is expanded by the kubelet from the env below: no shell in the way.
          args:
            - clean
            - /takes
            - --output
            - /out
            - --shard
            - $(JOB_COMPLETION_INDEX)/$(FACEDIT_SHARDS)
            - --jobs
            - "2"
          env:
            # Set by the Job controller too; declared here so the expansion above never depends
            # on the controller's injection.
            - name: JOB_COMPLETION_INDEX
              valueFrom:
                fieldRef:
                  fieldPath: metadata.annotations['batch.kubernetes.io/job-completion-index']
            - name: FACEDIT_SHARDS
              value: "4"
            - name: FACEDIT_STRENGTH
              value: "1.0"
            - name: FACEDIT_BUNDLE
              value: /opt/facedit/bundle
            - name: FACEDIT_LOG_JSON
              value: "true"
            - name: RUST_LOG
              value: info
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            runAsNonRoot: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: takes
              mountPath: /takes
              readOnly: true
            - name: out
              mountPath: /out
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: takes
          persistentVolumeClaim:
            claimName: facedit-takes
            readOnly: true
        - name: out
          persistentVolumeClaim:
            claimName: facedit-output
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
