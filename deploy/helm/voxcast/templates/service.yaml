# The replicas behind one name, and a headless twin whose DNS records list every ready pod (the router's
# server-template resolves them).
apiVersion: v1
kind: Service
metadata:
  name: {{ include "voxcast.name" . }}
  labels:
    {{- include "voxcast.labels" . | nindent 4 }}
spec:
  type: ClusterIP
  selector:
    {{- include "voxcast.selector" . | nindent 4 }}
  ports:
    - {name: http, port: {{ .Values.service.port }}, targetPort: http, protocol: TCP}
---
apiVersion: v1
kind: Service
metadata:
  name: {{ include "voxcast.name" . }}-pods
  labels:
    {{- include "voxcast.labels" . | nindent 4 }}
spec:
  clusterIP: None
  publishNotReadyAddresses: false
  selector:
    {{- include "voxcast.selector" . | nindent 4 }}
  ports:
    - {name: http, port: {{ .Values.service.port }}, targetPort: http, protocol: TCP}
