{{- if not .Values.store.existingSecret }}
{{- if not .Values.store.url }}{{ fail "store.url (VOXCAST_STORE_URL, s3://BUCKET/PREFIX) is required: replicas share their volumes through it" }}{{ end }}
# The store settings, read by every replica as environment variables (boto3 reads the AWS_* names).
apiVersion: v1
kind: Secret
metadata:
  name: {{ include "voxcast.storeSecret" . }}
  labels:
    {{- include "voxcast.labels" . | nindent 4 }}
type: Opaque
stringData:
  VOXCAST_STORE_URL: {{ .Values.store.url | quote }}
  {{- with .Values.store.endpointUrl }}
  VOXCAST_S3_ENDPOINT_URL: {{ . | quote }}
  {{- end }}
  AWS_ACCESS_KEY_ID: {{ .Values.store.accessKeyId | quote }}
  AWS_SECRET_ACCESS_KEY: {{ .Values.store.secretAccessKey | quote }}
  AWS_REGION: {{ .Values.store.region | quote }}
{{- end }}
