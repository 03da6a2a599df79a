# The workspace's server: gRPC (TLS, bearer tokens) for planners and bench workers, and the
# Prometheus endpoint (plain HTTP, GET /metrics) for the monitoring namespace. The
# NetworkPolicy beside it says who may reach which port.
apiVersion: v1
kind: Service
metadata:
  name: reach-server
  labels:
    app.kubernetes.io/name: reach-server
    app.kubernetes.io/component: server
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: reach-server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
    - name: metrics
      port: 9090
      targetPort: metrics
      protocol: TCP
