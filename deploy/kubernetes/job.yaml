# Workers for a bounded experiment: a Job of `parallelism` worker pods, instead of a Deployment
# that runs until it is deleted. Create the runs first: with --exit-when-done each pod exits 0
# once the coordinator has no run running or waiting, and the Job is then Complete. At
# activeDeadlineSeconds (the experiment's budget of wall-clock time) every pod still running
# gets SIGTERM, drains (--drain-timeout) and hands back what it did not finish; the coordinator
# keeps the runs, and a later Job (or the Deployment) continues them.
#
# As in workers.yaml: --threads equals the CPU request, and terminationGracePeriodSeconds is
# longer than the drain.
apiVersion: batch/v1
kind: Job
metadata:
  name: evolve-worker-batch
  labels:
    app.kubernetes.io/name: evolve
    app.kubernetes.io/component: worker
spec:
  parallelism: 8
  completions: 8
  activeDeadlineSeconds: 86400
  backoffLimit: 16
  template:
    metadata:
      labels:
        app.kubernetes.io/name: evolve
        app.kubernetes.io/component: worker
    spec:
      restartPolicy: OnFailure
      terminationGracePeriodSeconds: 90
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: evolve-worker
          image: localhost/evolve:0.1.0
          command: ["evolve-worker", "--threads", "4", "--drain-timeout", "60", "--exit-when-done"]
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
              cpu: "4"
              memory: 256Mi
            limits:
              cpu: "4"
              memory: 512Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
