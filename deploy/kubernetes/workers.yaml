# Workers for as long as there is work: scale with `kubectl scale deployment/evolve-worker
# --replicas=N`. A worker is stateless; a stopped one hands its unfinished jobs back.
#
# Each pod runs one evolve-worker with --threads equal to its CPU request (one trial thread per
# core). On SIGTERM a worker stops leasing and waits up to --drain-timeout seconds for the
# trials in progress before handing the rest back, so terminationGracePeriodSeconds is longer
# than the drain (90 > 60): the kubelet's SIGKILL never cuts a drain short.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: evolve-worker
  labels:
    app.kubernetes.io/name: evolve
    app.kubernetes.io/component: worker
spec:
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: evolve
      app.kubernetes.io/component: worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: evolve
        app.kubernetes.io/component: worker
    spec:
      terminationGracePeriodSeconds: 90
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: evolve-worker
          image: localhost/evolve:0.1.0
          # --threads matches the CPU request below; change both together.
          command: ["evolve-worker", "--threads", "2", "--drain-timeout", "60"]
          env:
            - name: EVOLVE_SERVER
              value: http://evolve-coordinator:50051
            - name: EVOLVE_LOG_FORMAT
              value: json
            - name: EVOLVE_TOKEN
              valueFrom:
                secretKeyRef:
                  name: evolve-token
                  key: token
          resources:
            requests:
              cpu: "2"
              memory: 256Mi
            limits:
              cpu: "2"
              memory: 512Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
