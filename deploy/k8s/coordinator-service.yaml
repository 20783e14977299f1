apiVersion: v1
kind: Service
metadata:
  name: mtcoord
spec:
  selector:
    app.kubernetes.io/name: mtcoord
  ports:
    - {name: grpc, port: 7070, targetPort: grpc}
    - {name: metrics, port: 9464, targetPort: metrics}
