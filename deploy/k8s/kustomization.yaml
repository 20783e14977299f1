# mtmarl on Kubernetes: one coordinator (StatefulSet + PVC for SQLite and
# artifacts), GPU train workers, CPU collect/eval workers with an HPA on the
# coordinator's queue-depth metric. Apply with:
#   kubectl create namespace mtmarl
#   kubectl -n mtmarl create secret generic mtmarl-token --from-file=token=./token
#   kubectl apply -k deploy/k8s
# (no default token exists: the Secret must be created from your own file).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: mtmarl
labels:
  - pairs:
      app.kubernetes.io/part-of: mtmarl
resources:
  - coordinator-configmap.yaml
  - coordinator-statefulset.yaml
  - coordinator-service.yaml
  - gpu-worker-deployment.yaml
  - cpu-worker-deployment.yaml
  - cpu-worker-hpa.yaml
images:
  - name: mtmarl
    newName: registry.example.org/mtmarl
    newTag: "0.1.0"
