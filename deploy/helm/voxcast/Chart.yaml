apiVersion: v2
name: voxcast
description: >-
  voxcast volume-rendering replicas over a shared S3-compatible object store, with the HAProxy routing
  layer that hashes on the volume id (GPU textures stay warm) and an HPA on render queue depth.
type: application
version: 0.1.0
appVersion: "0.1.0"
kubeVersion: ">=1.23.0-0"   # autoscaling/v2 and policy/v1
