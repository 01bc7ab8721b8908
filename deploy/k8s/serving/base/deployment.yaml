# One replica = one `omniskel serve` process with the model bundle in memory (on one GPU in the gpu/ variant).
# Scale-out is more replicas (hpa.yaml), not more processes per pod.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: omniskel
spec:
  replicas: 2
  revisionHistoryLimit: 5
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 1
      maxUnavailable: 0
  template:
    metadata:
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8000"
        prometheus.io/path: /metrics
    spec:
      # > preStop sleep (5 s) + OMNISKEL_DRAIN_TIMEOUT_S (30 s): the server drains on SIGTERM and exits by itself.
      terminationGracePeriodSeconds: 45
      # Service links would inject OMNISKEL_PORT, OMNISKEL_SERVICE_HOST, ... (from the Service named omniskel)
      # into the settings' own env namespace.
      enableServiceLinks: false
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: omniskel
              app.kubernetes.io/component: server
      containers:
        - name: omniskel
          image: omniskel
          imagePullPolicy: IfNotPresent
          # The image's entrypoint is `omniskel serve`; every setting comes from OMNISKEL_* env vars.
          ports:
            - name: http
              containerPort: 8000
              protocol: TCP
            - name: grpc
              containerPort: 50051
              protocol: TCP
          envFrom:
            - configMapRef:
                name: omniskel-config
          env:
            # Bearer keys for the API, one per line, from the omniskel-api-keys Secret (required: pods do not
            # start without it). The server re-reads the file when the Secret changes: keys rotate without a
            # restart. Health and metrics endpoints stay open without a key.
            - name: OMNISKEL_API_KEYS_FILE
              value: /etc/omniskel/keys/keys
          # Held until the model bundle is loaded and warmed up: gRPC health "readiness" turns SERVING only then,
          # so this also proves the gRPC port serves. Budget: 30 x 10 s = 300 s.
          startupProbe:
            grpc:
              port: 50051
              service: readiness
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 30
          # Out of the Service endpoints while draining, not warmed up, or broken by repeated out-of-memory errors.
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 2
          # Fails when queued work has seen no worker progress for OMNISKEL_WORKER_STALL_S (a hung worker);
          # a long batch still beats (every stage), so it is no restart.
          livenessProbe:
            httpGet:
              path: /livez
              port: http
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          lifecycle:
            # Keep serving while the endpoint removal reaches every node's proxy, then SIGTERM starts the drain.
            preStop:
              exec:
                command: ["sleep", "5"]
          resources:
            requests:
              cpu: "2"
              memory: 3Gi
            limits:
              memory: 4Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
            - name: api-keys
              mountPath: /etc/omniskel/keys
              readOnly: true
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
        - name: api-keys
          secret:
            secretName: omniskel-api-keys
            optional: false
