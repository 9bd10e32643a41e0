{{- if .Values.router.enabled }}
{{- $pods := printf "_http._tcp.%s-pods.%s.svc.cluster.local" (include "voxcast.name" .) .Release.Namespace }}
# The routing layer: HAProxy with the rules of deploy/haproxy/haproxy.cfg (CI checks they are the same),
# its servers found through the headless Service's SRV records (ready pods only; resolved every 5 s).
apiVersion: v1
kind: ConfigMap
metadata:
  name: {{ include "voxcast.name" . }}-router
  labels:
    {{- include "voxcast.labels" . | nindent 4 }}
data:
  haproxy.cfg: |
    global
        maxconn 4096

    resolvers cluster
        parse-resolv-conf
        hold valid 5s
        accepted_payload_size 8192

    defaults
        mode http
        option httplog
        log stdout format raw local0 info
        timeout connect 2s
        timeout client 120s
        timeout server 120s
        timeout http-request 30s
        timeout queue 30s
        option httpchk
        http-check send meth GET uri /healthz
        http-check expect status 200
        default-server check inter 1s fall 2 rise 2 maxconn 64 resolvers cluster init-addr none

    frontend voxcast
        bind :8080
        option forwardfor
        http-request set-var(txn.volume) path,field(3,/) if { path_reg ^/volumes/[^/]+ }
        acl post        method POST
        acl delete      method DELETE
        acl collection  path /volumes
        acl one_volume  path_reg ^/volumes/[^/]+$
        use_backend writes if post collection || delete one_volume
        use_backend by_volume if { var(txn.volume) -m found }
        default_backend any

    frontend health
        bind :8081
        http-request return status 200 content-type text/plain string ok

    backend by_volume
        balance hash var(txn.volume)
        hash-type consistent
        hash-balance-factor {{ .Values.router.hashBalanceFactor }}
        option http-buffer-request
        retry-on conn-failure empty-response junk-response response-timeout 503
        retries 3
        option redispatch 1
        server-template pod {{ .Values.router.maxPods }} {{ $pods }}

    backend writes
        balance leastconn
        retry-on conn-failure
        retries 2
        option redispatch 1
        server-template pod {{ .Values.router.maxPods }} {{ $pods }}

    backend any
        balance roundrobin
        option http-buffer-request
        retry-on conn-failure empty-response junk-response response-timeout 503
        retries 3
        option redispatch 1
        server-template pod {{ .Values.router.maxPods }} {{ $pods }}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: {{ include "voxcast.name" . }}-router
  labels:
    {{- include "voxcast.labels" . | nindent 4 }}
    app.kubernetes.io/component: router
spec:
  replicas: {{ .Values.router.replicas }}
  selector:
    matchLabels:
      app.kubernetes.io/name: voxcast
      app.kubernetes.io/instance: {{ .Release.Name }}
      app.kubernetes.io/component: router
  template:
    metadata:
      labels:
        {{- include "voxcast.labels" . | nindent 8 }}
        app.kubernetes.io/component: router
      annotations:
        checksum/config: {{ .Values.router | toJson | sha256sum }}
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 99
      containers:
        - name: haproxy
          image: {{ .Values.router.image }}
          args: ["-f", "/usr/local/etc/haproxy/haproxy.cfg"]
          ports:
            - {name: http, containerPort: 8080, protocol: TCP}
            - {name: health, containerPort: 8081, protocol: TCP}
          readinessProbe:
            httpGet: {path: /, port: health}
            periodSeconds: 5
          livenessProbe:
            httpGet: {path: /, port: health}
            periodSeconds: 10
          resources:
            {{- toYaml .Values.router.resources | nindent 12 }}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: config, mountPath: /usr/local/etc/haproxy}
            - {name: run, mountPath: /var/run}
      volumes:
        - name: config
          configMap: {name: {{ include "voxcast.name" . }}-router}
        - name: run
          emptyDir: {}
---
apiVersion: v1
kind: Service
metadata:
  name: {{ include "voxcast.name" . }}-router
  labels:
    {{- include "voxcast.labels" . | nindent 4 }}
spec:
  type: {{ .Values.router.service.type }}
  selector:
    app.kubernetes.io/name: voxcast
    app.kubernetes.io/instance: {{ .Release.Name }}
    app.kubernetes.io/component: router
  ports:
    - {name: http, port: {{ .Values.router.service.port }}, targetPort: http, protocol: TCP}
{{- end }}
