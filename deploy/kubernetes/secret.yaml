# The bearer token every client presents (server, workers, evolve-cli). Replace the value before
# the first apply, e.g. with the output of `openssl rand -hex 32`, or create the Secret yourself:
#   kubectl create secret generic evolve-token --from-literal=token="$(openssl rand -hex 32)"
# (and leave this file out of kustomization.yaml).
apiVersion: v1
kind: Secret
metadata:
  name: evolve-token
  labels:
    app.kubernetes.io/name: evolve
type: Opaque
stringData:
  token: replace-me-with-openssl-rand-hex-32
