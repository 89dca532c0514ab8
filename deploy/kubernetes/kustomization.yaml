# `kubectl apply -k deploy/kubernetes` applies the token, the coordinator and the worker
# Deployment; the bounded Job is applied on its own (`kubectl apply -f job.yaml`). Set the image
# to where you pushed the one deploy/Containerfile builds.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - secret.yaml
  - coordinator.yaml
  - workers.yaml
images:
  - name: localhost/evolve
    newName: localhost/evolve
    newTag: 0.1.0
