{{- define "voxcast.name" -}}{{ .Release.Name }}-voxcast{{- end -}}

{{- define "voxcast.labels" -}}
app.kubernetes.io/name: voxcast
app.kubernetes.io/instance: {{ .Release.Name }}
app.kubernetes.io/version: {{ .Chart.AppVersion | quote }}
helm.sh/chart: {{ .Chart.Name }}-{{ .Chart.Version }}
{{- end -}}

{{- define "voxcast.selector" -}}
app.kubernetes.io/name: voxcast
app.kubernetes.io/instance: {{ .Release.Name }}
app.kubernetes.io/component: renderer
{{- end -}}

{{- define "voxcast.storeSecret" -}}
{{- .Values.store.existingSecret | default (printf "%s-store" (include "voxcast.name" .)) -}}
{{- end -}}
