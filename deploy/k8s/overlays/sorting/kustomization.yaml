# The sorting workspace: its reach-server and its bench sweep, in the namespace rlgp.
# Before rendering: ../../make-secrets.sh writes secrets/ here (git-ignored).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: rlgp
namePrefix: sorting-
labels:
  - pairs:
      app.kubernetes.io/instance: sorting
    includeSelectors: true
resources:
  - ../../base
configMapGenerator:
  - name: reach-server-config
    files:
      - reach-server.toml
  # What the bench Job's shards plan and which server they ask (the Service of this overlay:
  # namePrefix + reach-server, in this namespace; its certificate names it).
  - name: bench
    literals:
      - scenario=/srv/rlgp/scenarios/sorting.toml
      - server=https://sorting-reach-server.rlgp.svc:50051
secretGenerator:
  # The server's: its certificate and key, the token file, and the CA for its probes.
  - name: reach-server-tls
    files:
      - secrets/tls.crt
      - secrets/tls.key
      - secrets/tokens
      - secrets/ca.pem
  # The bench workers': the CA and a query token only.
  - name: reach-client
    files:
      - secrets/ca.pem
      - secrets/query-token
