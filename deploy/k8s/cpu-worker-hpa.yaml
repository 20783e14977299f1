# Scales CPU workers on the coordinator's queue depth, exported on /metrics as
# mtcoord_queue_depth{queue="cpu"} and made available to the HPA as an External
# metric by a Prometheus adapter (rule in docs/deploy.md).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: mtworker-cpu
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: mtworker-cpu
  minReplicas: 1
  maxReplicas: 32
  metrics:
    - type: External
      external:
        metric:
          name: mtcoord_queue_depth
          selector:
            matchLabels:
              queue: cpu
        target:
          type: AverageValue
          averageValue: "4"
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
