# Collect and eval workers (CPU queue); scaled by cpu-worker-hpa.yaml.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mtworker-cpu
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: mtworker-cpu
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mtworker-cpu
    spec:
      terminationGracePeriodSeconds: 60
      containers:
        - name: mtworker
          image: mtmarl
          command: ["/usr/local/bin/mtworker"]
          args:
            - --coordinator=mtcoord:7070
            - --queue=cpu
            - --slots=1
            - --token-file=/var/run/mtmarl/token
            - --cache-dir=/cache
          resources:
            requests: {cpu: "2", memory: 4Gi}
            limits: {memory: 8Gi}
          volumeMounts:
            - {name: cache, mountPath: /cache}
            - {name: token, mountPath: /var/run/mtmarl, readOnly: true}
      volumes:
        - name: cache
          emptyDir: {}
        - name: token
          secret: {secretName: mtmarl-token}
