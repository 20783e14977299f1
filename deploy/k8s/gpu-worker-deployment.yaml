# Train workers: one GPU each (the paper used one A100 per run). Preemption:
# Kubernetes sends SIGTERM; mtworker checkpoints within the grace period and
# reports PREEMPTED, so the job resumes elsewhere from that checkpoint.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mtworker-gpu
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: mtworker-gpu
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mtworker-gpu
    spec:
      terminationGracePeriodSeconds: 120
      containers:
        - name: mtworker
          image: mtmarl
          command: ["/usr/local/bin/mtworker"]
          args:
            - --coordinator=mtcoord:7070
            - --queue=gpu
            - --device=auto
            - --token-file=/var/run/mtmarl/token
            - --cache-dir=/cache
          resources:
            requests: {cpu: "8", memory: 32Gi}
            limits: {nvidia.com/gpu: 1, memory: 64Gi}
          volumeMounts:
            - {name: cache, mountPath: /cache}
            - {name: token, mountPath: /var/run/mtmarl, readOnly: true}
      volumes:
        - name: cache
          emptyDir: {}
        - name: token
          secret: {secretName: mtmarl-token}
