apiVersion: v1
kind: ConfigMap
metadata:
  name: mtcoord-config
data:
  # mtcoord --config: lease timings and retry budgets (docs/coordinator.md).
  mtcoord.yaml: |
    heartbeat_interval_ms: 10000
    lease_ttl_ms: 60000
    reaper_interval_ms: 5000
    synchronous: NORMAL
    log_format: json
