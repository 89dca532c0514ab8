# The coordinator: one evolve-server, its SQLite database on a persistent volume.
#
# Ports: 50051 is the gRPC API (token, optionally TLS) for workers and evolve-cli; 50052 is the
# plaintext grpc.health.v1 port the kubelet probes (it answers NOT_SERVING as soon as shutdown
# begins, so the Service stops routing to a stopping coordinator); 9090 is the Prometheus
# endpoint.
#
# One replica only: a database has one coordinator (the server holds a lock beside the SQLite
# file, or an advisory lock in PostgreSQL). With PostgreSQL the volume is not needed: see the
# commented EVOLVE_DB below.
apiVersion: v1
kind: Service
metadata:
  name: evolve-coordinator
  labels:
    app.kubernetes.io/name: evolve
    app.kubernetes.io/component: coordinator
spec:
  selector:
    app.kubernetes.io/name: evolve
    app.kubernetes.io/component: coordinator
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
    - name: metrics
      port: 9090
      targetPort: metrics
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: evolve-coordinator
  labels:
    app.kubernetes.io/name: evolve
    app.kubernetes.io/component: coordinator
spec:
  replicas: 1
  serviceName: evolve-coordinator
  selector:
    matchLabels:
      app.kubernetes.io/name: evolve
      app.kubernetes.io/component: coordinator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: evolve
        app.kubernetes.io/component: coordinator
    spec:
      # The server stops accepting, finishes the calls in flight and checkpoints the database;
      # workers' leases survive a restart (they are re-queued at start).
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: evolve-server
          image: localhost/evolve:0.1.0
          command: ["evolve-server", "start"]
          env:
            - name: EVOLVE_LISTEN
              value: "0.0.0.0:50051"
            - name: EVOLVE_HEALTH_LISTEN
              value: "0.0.0.0:50052"
            - name: EVOLVE_METRICS_LISTEN
              value: "0.0.0.0:9090"
            - name: EVOLVE_LOG_FORMAT
              value: json
            - name: EVOLVE_DB
              value: /data/evolve.db
            # PostgreSQL instead of the volume: the URL from a Secret, e.g.
            #   kubectl create secret generic evolve-postgres \
            #     --from-literal=url='postgres://evolve:PASSWORD@postgres:5432/evolve'
            # then replace EVOLVE_DB above with:
            # - name: EVOLVE_DB
            #   valueFrom:
            #     secretKeyRef:
            #       name: evolve-postgres
            #       key: url
            # and delete volumeMounts and volumeClaimTemplates.
            - name: EVOLVE_TOKEN
              valueFrom:
                secretKeyRef:
                  name: evolve-token
                  key: token
          ports:
            - name: grpc
              containerPort: 50051
            - name: health
              containerPort: 50052
            - name: metrics
              containerPort: 9090
          startupProbe:
            grpc:
              port: 50052
            periodSeconds: 2
            # Migrations and the integrity check of a large database run before serving.
            failureThreshold: 150
          readinessProbe:
            grpc:
              port: 50052
            periodSeconds: 5
            failureThreshold: 1
          livenessProbe:
            grpc:
              port: 50052
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests:
              cpu: "1"
              memory: 256Mi
            limits:
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /data
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 2Gi
