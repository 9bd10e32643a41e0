# voxcast chart values (README, "Deploy"). Every VOXCAST_* setting the service reads can be set in `env`.

image:
  repository: voxcast        # the image built from docker/Dockerfile, pushed where the cluster pulls from
  tag: ""                    # default: the chart's appVersion
  pullPolicy: IfNotPresent

replicas: 2                  # the starting count; the HPA (below) moves it within its bounds

# One GPU per pod when enabled (the NVIDIA device plugin's resource); otherwise the pods render on the CPU
# with Mesa llvmpipe: the same image either way.
gpu:
  enabled: false
  resource: nvidia.com/gpu
  nodeSelector: {}           # e.g. {nvidia.com/gpu.present: "true"}
  tolerations: []

resources:
  requests: {cpu: "2", memory: 4Gi}
  limits: {memory: 8Gi}

# The shared store. With `existingSecret` the chart uses that Secret (keys as below); otherwise it creates
# one from these values. VOXCAST_STORE_URL is required: replicas without a shared store are not stateless.
store:
  existingSecret: ""
  url: s3://voxcast/volumes            # VOXCAST_STORE_URL
  endpointUrl: ""                      # VOXCAST_S3_ENDPOINT_URL (MinIO, SeaweedFS, Ceph); empty = AWS S3
  accessKeyId: ""                      # AWS_ACCESS_KEY_ID
  secretAccessKey: ""                  # AWS_SECRET_ACCESS_KEY
  region: us-east-1                    # AWS_REGION

# The local cache of each pod (VOXCAST_DATA_DIR): an emptyDir, sized like VOXCAST_CACHE_BYTES plus room.
cache:
  bytes: 21474836480                   # VOXCAST_CACHE_BYTES (20 GiB)
  ttlSeconds: 1                        # VOXCAST_CACHE_TTL_S
  sizeLimit: 24Gi

env: {}                                # more VOXCAST_* settings, e.g. {VOXCAST_RENDER_QUEUE_SIZE: "8"}
token:
  existingSecret: ""                   # a Secret with key VOXCAST_TOKEN: the API then asks for a bearer token

service:
  port: 8000

podDisruptionBudget:
  minAvailable: 1

# Scales on the render queue depth each pod exposes at /metrics (voxcast_render_queue_depth), served to the
# HPA as a custom metric by prometheus-adapter with the rule in prometheus-adapter-values.yaml.
autoscaling:
  enabled: true
  minReplicas: 2
  maxReplicas: 8
  targetQueueDepth: "2"                # average renders waiting per pod before another pod is added

# The routing layer: HAProxy hashing on the volume id (deploy/haproxy/haproxy.cfg, the same rules), which
# finds the pods through the headless Service's DNS records.
router:
  enabled: true
  image: haproxy:2.6
  replicas: 2
  maxPods: 16                          # server slots in HAProxy (>= autoscaling.maxReplicas)
  hashBalanceFactor: 150
  service:
    type: ClusterIP
    port: 80
  resources:
    requests: {cpu: 250m, memory: 128Mi}
    limits: {memory: 256Mi}
