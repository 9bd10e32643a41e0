{{- if .Values.autoscaling.enabled }}
# Adds pods while renders queue up. The metric comes from each pod's /metrics through prometheus-adapter
# (the rule: prometheus-adapter-values.yaml beside this chart).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: {{ include "voxcast.name" . }}
  labels:
    {{- include "voxcast.labels" . | nindent 4 }}
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: {{ include "voxcast.name" . }}
  minReplicas: {{ .Values.autoscaling.minReplicas }}
  maxReplicas: {{ .Values.autoscaling.maxReplicas }}
  metrics:
    - type: Pods
      pods:
        metric: {name: voxcast_render_queue_depth}
        target: {type: AverageValue, averageValue: {{ .Values.autoscaling.targetQueueDepth | quote }}}
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300   # a new pod's cache and textures are worth keeping a while
{{- end }}
