# Voluntary disruptions (node drains, upgrades) keep at least this many renderers serving.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: {{ include "voxcast.name" . }}
  labels:
    {{- include "voxcast.labels" . | nindent 4 }}
spec:
  minAvailable: {{ .Values.podDisruptionBudget.minAvailable }}
  selector:
    matchLabels:
      {{- include "voxcast.selector" . | nindent 6 }}
