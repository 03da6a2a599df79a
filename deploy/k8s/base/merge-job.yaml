# `lgp bench merge` of the four shard folders into bench/merged: the folder (runs.csv,
# runs.json, summary.md, bench.svg) the one-process bench writes. Kubernetes has no Job
# dependencies: it is created suspended and resumed once the bench Job is complete (README.md
# in this folder, "Run the sweep").
apiVersion: batch/v1
kind: Job
metadata:
  name: bench-merge
  labels:
    app.kubernetes.io/name: lgp-bench
    app.kubernetes.io/component: merge
spec:
  suspend: true
  completions: 1
  parallelism: 1
  backoffLimit: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: lgp-bench
        app.kubernetes.io/component: merge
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
            - merge
            - /var/lib/lgp/bench/shard-0
            - /var/lib/lgp/bench/shard-1
            - /var/lib/lgp/bench/shard-2
            - /var/lib/lgp/bench/shard-3
            - --out
            - /var/lib/lgp/bench/merged
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
          # Not measured: it reads and writes the runs' rows (a few hundred), no planning.
          resources:
            requests:
              cpu: 100m
              memory: 64Mi
            limits:
              cpu: "1"
              memory: 256Mi
          volumeMounts:
            - name: results
              mountPath: /var/lib/lgp
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: bench-results
