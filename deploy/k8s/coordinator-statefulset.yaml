# The coordinator is the single source of truth: exactly one replica, its
# SQLite index and artifact store on a ReadWriteOnce volume.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: mtcoord
spec:
  serviceName: mtcoord
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: mtcoord
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mtcoord
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 60
      containers:
        - name: mtcoord
          image: mtmarl
          command: ["/usr/local/bin/mtcoord"]
          args:
            - --data-dir=/data
            - --listen=0.0.0.0:7070
            - --metrics-listen=0.0.0.0:9464
            - --config=/etc/mtmarl/mtcoord.yaml
            - --token-file=/var/run/mtmarl/token
            # In-cluster traffic is plaintext; for TLS mount a cert Secret and
            # use --tls-cert/--tls-key instead of this flag.
            - --allow-plaintext
          ports:
            - {name: grpc, containerPort: 7070}
            - {name: metrics, containerPort: 9464}
          readinessProbe:
            grpc: {port: 7070}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 7070}
            periodSeconds: 20
            failureThreshold: 6
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {memory: 4Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
            - {name: config, mountPath: /etc/mtmarl}
            - {name: token, mountPath: /var/run/mtmarl, readOnly: true}
      volumes:
        - name: config
          configMap: {name: mtcoord-config}
        - name: token
          secret: {secretName: mtmarl-token}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 200Gi
