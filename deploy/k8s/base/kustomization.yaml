# The objects of one workspace: its reach-server (StatefulSet, Service, NetworkPolicy) and its
# bench sweep (an Indexed Job of 4 shards, the merge Job, the shared results volume). Each
# overlay (../overlays/NAME) names them for its workspace and adds the server's config file,
# the bench's scenario and server address, and the Secrets.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/part-of: r-lgp
    includeTemplates: true
resources:
  - statefulset.yaml
  - service.yaml
  - networkpolicy.yaml
  - bench-results-pvc.yaml
  - bench-job.yaml
  - merge-job.yaml
# The image of deploy/container (its build-and-smoke.sh tags it localhost/rlgp:dev). Another
# registry or tag: `kustomize edit set image r-lgp=REGISTRY/rlgp:TAG` in an overlay.
images:
  - name: r-lgp
    newName: localhost/rlgp
    newTag: dev
