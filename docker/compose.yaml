# voxcast with Docker Compose. Pick ONE profile (both would share the data volume and the port):
#   docker compose -f docker/compose.yaml --profile cpu up -d --build    Mesa llvmpipe, any host
#   docker compose -f docker/compose.yaml --profile gpu up -d --build    NVIDIA GPU (NVIDIA container toolkit)
# Settings come from the shell or docker/.env (compose reads it for ${...} and for the pass-through entries
# below); docker/README.md lists them all. An entry with no value passes the variable through when it is
# set and leaves it unset otherwise, so the server's own default (server/config.py) applies.
name: voxcast

x-voxcast: &voxcast
  image: voxcast:${VOXCAST_IMAGE_TAG:-0.1.0}
  build:
    context: ..
    dockerfile: docker/Dockerfile
  init: true                 # a tiny init as PID 1 reaps children and forwards SIGTERM to the server
  restart: unless-stopped
  stop_grace_period: 20s     # lets in-flight renders finish
  ports:
    # Published on the host's loopback unless VOXCAST_PUBLISH_ADDR says otherwise (e.g. 0.0.0.0): the API
    # is open to anyone who reaches it when VOXCAST_TOKEN is not set.
    - "${VOXCAST_PUBLISH_ADDR:-127.0.0.1}:${VOXCAST_PORT:-8000}:${VOXCAST_PORT:-8000}"
  environment:
    VOXCAST_HOST: 0.0.0.0                  # inside the container: reachable through the published port
    VOXCAST_PORT: ${VOXCAST_PORT:-8000}
    VOXCAST_DATA_DIR: /data                # the named volume below; move the data by changing the volume
    VOXCAST_LOG_LEVEL: ${VOXCAST_LOG_LEVEL:-info}
    VOXCAST_TOKEN:
    VOXCAST_CORS_ORIGINS:
    VOXCAST_DEMO_VOLUME:
    VOXCAST_MAX_VOLUME_BYTES:
    VOXCAST_MAX_UPLOAD_BYTES:
    VOXCAST_MAX_IMAGE_PIXELS:
    VOXCAST_MAX_SAMPLES_PER_RAY:
    VOXCAST_MAX_SAMPLES_PER_FRAME:
    VOXCAST_MAX_SHADOW_SAMPLES_PER_FRAME:
    VOXCAST_GPU_BUDGET_BYTES:
    VOXCAST_RENDER_QUEUE_SIZE:
    VOXCAST_GL_DEVICE:
    VOXCAST_MARCH:
    VOXCAST_STORE_URL:
    VOXCAST_S3_ENDPOINT_URL:
    VOXCAST_CACHE_BYTES:
    VOXCAST_CACHE_TTL_S:
    VOXCAST_REPLICA_NAME:
    AWS_ACCESS_KEY_ID:                     # the object store's credentials (boto3 reads the standard AWS_* names)
    AWS_SECRET_ACCESS_KEY:
    AWS_SESSION_TOKEN:
    AWS_REGION:
    LP_NUM_THREADS:                        # Mesa llvmpipe's render threads (default: every CPU it sees)
  volumes:
    - voxcast-data:/data
  healthcheck:
    test: ["CMD", "python3", "/opt/voxcast/healthcheck.py"]
    interval: 30s
    timeout: 5s
    start_period: 60s        # GL context and demo volume come up first
    retries: 3

services:
  voxcast-cpu:
    <<: *voxcast
    profiles: [cpu]

  voxcast-gpu:
    <<: *voxcast
    profiles: [gpu]
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              # Docker turns the listed driver capabilities into NVIDIA_DRIVER_CAPABILITIES, replacing the
              # image's: "graphics" mounts the EGL driver; compute and utility keep libcuda and nvidia-smi.
              capabilities: [gpu, graphics, compute, utility]

volumes:
  voxcast-data:
