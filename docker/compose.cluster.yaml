# A voxcast cluster on one Docker host: SeaweedFS (the S3 object store), three stateless replicas over it,
# and HAProxy in front, routing each volume's requests to one replica (deploy/haproxy/haproxy.cfg).
#   docker compose -f docker/compose.cluster.yaml up -d --build
#   curl http://127.0.0.1:8080/healthz        # through the balancer; X-Voxcast-Replica says who answered
# The same cluster runs without containers as `make cluster` (tests/cluster). This file is validated in CI
# (scripts/deploy-check.sh, with compose's own loader) but has not been run: no machine here has a Docker
# engine. Add `--scale` by adding replicaN services and servers (HAProxy lists them by name).
name: voxcast-cluster

x-replica: &replica
  image: voxcast:${VOXCAST_IMAGE_TAG:-0.1.0}
  build:
    context: ..
    dockerfile: docker/Dockerfile
  init: true
  restart: unless-stopped
  stop_grace_period: 20s
  depends_on:
    bucket:
      condition: service_completed_successfully
  environment: &replica-env
    VOXCAST_HOST: 0.0.0.0
    VOXCAST_PORT: "8000"
    VOXCAST_DATA_DIR: /data                 # each replica's own bounded cache (an anonymous volume)
    VOXCAST_STORE_URL: s3://voxcast/volumes
    VOXCAST_S3_ENDPOINT_URL: http://seaweedfs:8333
    VOXCAST_CACHE_BYTES: ${VOXCAST_CACHE_BYTES:-10737418240}
    VOXCAST_CACHE_TTL_S: ${VOXCAST_CACHE_TTL_S:-1}
    VOXCAST_TOKEN:
    AWS_ACCESS_KEY_ID: ${AWS_ACCESS_KEY_ID:-voxcast}          # SeaweedFS without an identity file takes any key
    AWS_SECRET_ACCESS_KEY: ${AWS_SECRET_ACCESS_KEY:-voxcast}
    AWS_REGION: us-east-1
  volumes:
    - /data
  healthcheck:
    test: ["CMD", "python3", "/opt/voxcast/healthcheck.py"]
    interval: 10s
    timeout: 5s
    start_period: 60s
    retries: 3

services:
  seaweedfs:
    image: chrislusf/seaweedfs:4.48
    command: ["server", "-dir=/data", "-s3", "-s3.port=8333", "-filer", "-volume.max=0"]
    restart: unless-stopped
    volumes:
      - seaweedfs-data:/data
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:9333/cluster/status"]
      interval: 5s
      timeout: 3s
      retries: 20

  bucket:  # one-shot: the bucket the replicas share (idempotent)
    image: chrislusf/seaweedfs:4.48
    depends_on:
      seaweedfs:
        condition: service_healthy
    entrypoint: ["/bin/sh", "-c"]
    command: ["echo 's3.bucket.create -name voxcast' | weed shell -master=seaweedfs:9333"]
    restart: "no"

  replica1:
    <<: *replica
    environment:
      <<: *replica-env
      VOXCAST_REPLICA_NAME: replica1
  replica2:
    <<: *replica
    environment:
      <<: *replica-env
      VOXCAST_REPLICA_NAME: replica2
  replica3:
    <<: *replica
    environment:
      <<: *replica-env
      VOXCAST_REPLICA_NAME: replica3

  balancer:
    image: haproxy:2.6
    command: ["haproxy", "-f", "/usr/local/etc/haproxy/haproxy.cfg"]
    restart: unless-stopped
    depends_on:
      replica1: {condition: service_healthy}
      replica2: {condition: service_healthy}
      replica3: {condition: service_healthy}
    environment:
      VOXCAST_LB_BIND: 0.0.0.0:8080
      VOXCAST_LB_SOCKET: /tmp/haproxy.sock
      VOXCAST_REPLICA1: replica1:8000
      VOXCAST_REPLICA2: replica2:8000
      VOXCAST_REPLICA3: replica3:8000
    volumes:
      - ../deploy/haproxy/haproxy.cfg:/usr/local/etc/haproxy/haproxy.cfg:ro
    ports:
      - "${VOXCAST_PUBLISH_ADDR:-127.0.0.1}:8080:8080"

volumes:
  seaweedfs-data:
