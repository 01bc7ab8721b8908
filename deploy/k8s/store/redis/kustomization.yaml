# The shared job store for the serving replicas: one Redis with an append-only file on a PersistentVolume.
# kubectl apply -k deploy/k8s/store/redis   (before the serving variant; or use an external Redis, deploy/README.md)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/name: omniskel
      app.kubernetes.io/component: store
    includeSelectors: true
resources:
  - statefulset.yaml
  - service.yaml
