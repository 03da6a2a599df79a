# The bench sweep's results, shared by its shards and the merge: shard K writes
# bench/shard-K, the merge bench/merged. ReadWriteMany: the four shards may run on different
# nodes (a storage class that offers it, e.g. NFS or CephFS).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: bench-results
  labels:
    app.kubernetes.io/name: lgp-bench
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 1Gi
