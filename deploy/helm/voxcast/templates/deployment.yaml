# The renderer replicas: stateless (volumes in the object store, a local cache in an emptyDir), so any pod
# serves any volume; the router keeps each volume's renders on one pod so its texture stays resident.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: {{ include "voxcast.name" . }}
  labels:
    {{- include "voxcast.labels" . | nindent 4 }}
    app.kubernetes.io/component: renderer
spec:
  {{- if not .Values.autoscaling.enabled }}
  replicas: {{ .Values.replicas }}
  {{- end }}
  selector:
    matchLabels:
      {{- include "voxcast.selector" . | nindent 6 }}
  strategy:
    type: RollingUpdate
    rollingUpdate: {maxUnavailable: 0, maxSurge: 1}
  template:
    metadata:
      labels:
        {{- include "voxcast.labels" . | nindent 8 }}
        app.kubernetes.io/component: renderer
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: {{ .Values.service.port | quote }}
        prometheus.io/path: /metrics
        checksum/store: {{ include (print $.Template.BasePath "/secret.yaml") . | sha256sum }}
    spec:
      terminationGracePeriodSeconds: 30     # in-flight renders finish after SIGTERM
      securityContext:
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        runAsNonRoot: true
      {{- if .Values.gpu.enabled }}
      {{- with .Values.gpu.nodeSelector }}
      nodeSelector:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      {{- with .Values.gpu.tolerations }}
      tolerations:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      {{- end }}
      containers:
        - name: voxcast
          image: "{{ .Values.image.repository }}:{{ .Values.image.tag | default .Chart.AppVersion }}"
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          ports:
            - {name: http, containerPort: {{ .Values.service.port }}, protocol: TCP}
          env:
            - {name: VOXCAST_PORT, value: {{ .Values.service.port | quote }}}
            - {name: VOXCAST_DATA_DIR, value: /data}
            - {name: VOXCAST_CACHE_BYTES, value: {{ .Values.cache.bytes | int64 | quote }}}
            - {name: VOXCAST_CACHE_TTL_S, value: {{ .Values.cache.ttlSeconds | quote }}}
            - {name: MESA_SHADER_CACHE_DIR, value: /tmp/mesa-shader-cache}   # the root filesystem is read-only
            - name: VOXCAST_REPLICA_NAME           # X-Voxcast-Replica: the pod's name
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
            {{- if .Values.gpu.enabled }}
            - {name: NVIDIA_DRIVER_CAPABILITIES, value: "compute,utility,graphics"}   # graphics: the EGL driver
            {{- end }}
            {{- if .Values.token.existingSecret }}
            - name: VOXCAST_TOKEN
              valueFrom: {secretKeyRef: {name: {{ .Values.token.existingSecret }}, key: VOXCAST_TOKEN}}
            {{- end }}
            {{- range $k, $v := .Values.env }}
            - {name: {{ $k }}, value: {{ $v | quote }}}
            {{- end }}
          envFrom:
            - secretRef: {name: {{ include "voxcast.storeSecret" . }}}
          # GL context up and shaders compiled (tens of seconds on a CPU host) before the other probes count
          startupProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 2
            failureThreshold: 90
          # out of the Service while the renderer is down or the store unreachable; back by itself
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
            failureThreshold: 2
          # restart only a process that no longer answers: a store outage is not fixed by a restart
          livenessProbe:
            httpGet: {path: /livez, port: http}
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          resources:
            requests:
              {{- toYaml .Values.resources.requests | nindent 14 }}
            limits:
              {{- toYaml .Values.resources.limits | nindent 14 }}
              {{- if .Values.gpu.enabled }}
              {{ .Values.gpu.resource }}: 1
              {{- end }}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: cache, mountPath: /data}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: cache
          emptyDir: {sizeLimit: {{ .Values.cache.sizeLimit }}}
        - name: tmp
          emptyDir: {sizeLimit: 4Gi}
