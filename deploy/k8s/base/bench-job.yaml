# The bench sweep of the workspace, cut into 4 shards that run at once against its server (all
# of them fill and use the one solution library): shard K (JOB_COMPLETION_INDEX) runs the seeds
# at positions K, K+4, ... and writes bench/shard-K on the shared volume, each run as it
# finishes. Created suspended: resume it once the server is ready (README.md in this folder,
# "Run the sweep"); bench-merge puts the four folders together once this Job is complete.
apiVersion: batch/v1
kind: Job
metadata:
  name: bench
  labels:
    app.kubernetes.io/name: lgp-bench
    app.kubernetes.io/component: bench
spec:
  suspend: true
  completionMode: Indexed
  completions: 4
  parallelism: 4
  # A failed shard is tried once more; with --resume the retry runs only the seeds the failed
  # pod had not finished (runs.jsonl holds each run as it finished).
  backoffLimitPerIndex: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: lgp-bench
        app.kubernetes.io/component: bench
        # The server's NetworkPolicy lets pods with this label reach its gRPC port.
        r-lgp/reach-client: "true"
    spec:
      restartPolicy: Never
      enableServiceLinks: false
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: lgp
          image: r-lgp
          imagePullPolicy: IfNotPresent
          command: [/usr/local/bin/lgp]
          args:
            - bench
            - --scenario
            - $(SCENARIO)
            - --server
            - $(REACH_SERVER)
            - --runs
            - "100"
            - --first-seed
            - "1"
            - --modes
            - rlgp,baseline
            - --shard
            - $(JOB_COMPLETION_INDEX)/4
            - --resume
            - --out
            - /var/lib/lgp/bench/shard-$(JOB_COMPLETION_INDEX)
          env:
            # The Job controller sets it too; given here so that the args' $(...) name a
            # variable of this spec.
            - name: JOB_COMPLETION_INDEX
              valueFrom:
                fieldRef:
                  fieldPath: metadata.annotations['batch.kubernetes.io/job-completion-index']
            - name: SCENARIO
              valueFrom:
                configMapKeyRef:
                  name: bench
                  key: scenario
            - name: REACH_SERVER
              valueFrom:
                configMapKeyRef:
                  name: bench
                  key: server
            - name: RLGP_TLS_CA
              value: /etc/r-lgp/client/ca.pem
            # A query token: paths and heuristics, not BuildGraph or GetGraph.
            - name: RLGP_TOKEN
              valueFrom:
                secretKeyRef:
                  name: reach-client
                  key: query-token
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
          # Measured (README.md in this folder, "Resources"): `lgp bench --server` peaks at
          # 15 MiB RSS and 0.6-0.8 of a core on these workspaces.
          resources:
            requests:
              cpu: 500m
              memory: 64Mi
            limits:
              cpu: "1"
              memory: 256Mi
          volumeMounts:
            - name: results
              mountPath: /var/lib/lgp
            - name: client
              mountPath: /etc/r-lgp/client
              readOnly: true
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: bench-results
        - name: client
          secret:
            secretName: reach-client
            defaultMode: 0440
