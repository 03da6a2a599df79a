# One reach-server per workspace: one replica (the graph and the solution library of a
# workspace live in one process), its library on the pod's own PersistentVolumeClaim. Every
# setting comes from the config file (ConfigMap `reach-server-config`, made by each overlay
# from its reach-server.toml); the TLS certificate, key and token file from the Secret
# `reach-server-tls` (made by each overlay from the files ../make-secrets.sh writes).
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: reach-server
  labels:
    app.kubernetes.io/name: reach-server
    app.kubernetes.io/component: server
spec:
  serviceName: reach-server
  replicas: 1
  podManagementPolicy: OrderedReady
  updateStrategy:
    type: RollingUpdate
  selector:
    matchLabels:
      app.kubernetes.io/name: reach-server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: reach-server
        app.kubernetes.io/component: server
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      # Kubernetes would otherwise put one variable per Service of the namespace into the
      # environment; the server reads RLGP_* variables as settings.
      enableServiceLinks: false
      automountServiceAccountToken: false
      # SIGTERM: health NOT_SERVING, in-flight calls drained, the library flushed, exit 0.
      terminationGracePeriodSeconds: 30
      securityContext:
        # The image's user (deploy/container/Containerfile: USER 10001:10001).
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        # The volume and the Secret's files are given this group (the Secret's mode is 0440).
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: reach-server
          image: r-lgp
          imagePullPolicy: IfNotPresent
          command: [/usr/local/bin/reach-server]
          args: [--config, /etc/reach-server/config/reach-server.toml]
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: metrics
              containerPort: 9090
              protocol: TCP
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
          # Measured (README.md in this folder, "Resources"): RSS 12 MiB once the graph is
          # built (0.5 s for either workspace); under 32 clients with the default caps 48 -> 114
          # MiB in 60 s (BENCHMARKS.md, "The node cap under the mixed load") and at most 136 MiB
          # in 180 s; sled's page cache is bounded at 64 MiB. CPU was not measured apart from the
          # clients sharing the 2 cores; uncached queries take the graph's lock one at a time,
          # so one core is requested and a second allowed.
          resources:
            requests:
              cpu: "1"
              memory: 160Mi
            limits:
              cpu: "2"
              memory: 320Mi
          # The probe's own gRPC health check over TLS (the kubelet's grpc probe has no TLS);
          # health needs no token. The certificate names localhost (../make-secrets.sh).
          # Health is NOT_SERVING while the graph is built and while the store fails to flush.
          startupProbe:
            exec:
              command: [/usr/local/bin/reach-probe, --addr, "https://localhost:50051",
                        --tls-ca, /etc/reach-server/tls/ca.pem, --timeout, "5"]
            periodSeconds: 10
            timeoutSeconds: 8
            # Up to 10 minutes for the first graph build (0.5 s measured for these two
            # workspaces); a restart restores the graph from the db.
            failureThreshold: 60
          readinessProbe:
            exec:
              command: [/usr/local/bin/reach-probe, --addr, "https://localhost:50051",
                        --tls-ca, /etc/reach-server/tls/ca.pem, --timeout, "5"]
            periodSeconds: 10
            timeoutSeconds: 8
            failureThreshold: 2
          # Restarted only after 3 minutes without SERVING (a store that does not come back;
          # the server retries a failing flush every second on its own first).
          livenessProbe:
            exec:
              command: [/usr/local/bin/reach-probe, --addr, "https://localhost:50051",
                        --tls-ca, /etc/reach-server/tls/ca.pem, --timeout, "5"]
            periodSeconds: 30
            timeoutSeconds: 8
            failureThreshold: 6
          volumeMounts:
            - name: db
              mountPath: /var/lib/reach-server
            - name: config
              mountPath: /etc/reach-server/config
              readOnly: true
            - name: tls
              mountPath: /etc/reach-server/tls
              readOnly: true
      volumes:
        - name: config
          configMap:
            name: reach-server-config
        - name: tls
          secret:
            secretName: reach-server-tls
            defaultMode: 0440
  volumeClaimTemplates:
    - metadata:
        name: db
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests:
            storage: 2Gi
