# Only the planners and bench workers of this workspace (pods labelled
# r-lgp/reach-client: "true", as the bench Jobs' pods are) reach the gRPC port, and only the
# monitoring namespace reaches the metrics port. The server's exec probes run inside its pod
# and need no rule. Nothing else may connect.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: reach-server
  labels:
    app.kubernetes.io/name: reach-server
    app.kubernetes.io/component: server
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: reach-server
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              r-lgp/reach-client: "true"
      ports:
        - port: 50051
          protocol: TCP
    - from:
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: monitoring
      ports:
        - port: 9090
          protocol: TCP
