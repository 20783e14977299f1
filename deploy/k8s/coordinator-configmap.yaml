apiVersion: v1
kind: ConfigMap
metadata:
  name: mtcoord-config
data:
  # mtcoord --config: lease timings and retry budgets (docs/coordinator.md).
  mtcoord.yaml: |
    heartbeat_seconds: 10
    lease_ttl_seconds: 60
    max_error_retries: 3
    max_lost_retries: 5
