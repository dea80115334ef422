# A standing KubeRay RayCluster for mapper-pbt, with Ray token authentication (KubeRay v1.6 or newer).
#   kubectl create secret generic mapper-pbt-ray-token --from-file=auth_token=$HOME/.ray/auth_token
#   kubectl apply -f infra/kuberay/raycluster.yaml
# then submit jobs against it (infra/README.md). Sized for jobs/cluster.yaml: 64 members x 3 CPUs = 192
# CPUs = 12 worker pods of 16 CPUs, scaled up from zero by the in-tree autoscaler.
#
# Token authentication: `authOptions.mode: token` makes the operator set RAY_AUTH_MODE=token and
# RAY_AUTH_TOKEN (from the Secret named in secretName, key auth_token) on every Ray container, including
# the autoscaler's. The Secret is created by hand from the token you also use locally, so it is never
# committed. (KubeRay v1.5.1 has authOptions without secretName: it then generates a Secret itself.)
---
# Shared storage for results: members on every pod write their own Parquet files under
# /mnt/results/<run_id>/, so the volume must be ReadWriteMany (EFS, Filestore, NFS, CephFS ...).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: mapper-pbt-results
spec:
  accessModes: ["ReadWriteMany"]
  storageClassName: standard-rwx   # replace with a ReadWriteMany class of your cluster
  resources:
    requests:
      storage: 100Gi               # Parquet tables and checkpoints of many runs
---
apiVersion: ray.io/v1
kind: RayCluster
metadata:
  name: mapper-pbt
  labels:
    app.kubernetes.io/name: mapper-pbt
spec:
  rayVersion: "2.60.0"             # must equal the Ray in the image (pinned in pyproject.toml)
  enableInTreeAutoscaling: true
  authOptions:
    mode: token
    secretName: mapper-pbt-ray-token
  headGroupSpec:
    rayStartParams:
      num-cpus: "0"                # no members on the head: it keeps GCS, the dashboard and the driver responsive
      dashboard-host: "0.0.0.0"    # reachable through the head Service (and `kubectl port-forward`)
    template:
      spec:
        containers:
          - name: ray-head
            image: registry.example.com/mapper-pbt:0.1.0-ray2.60.0
            env:
              - name: OMP_NUM_THREADS
                value: "1"
            ports:
              - containerPort: 6379
                name: gcs-server
              - containerPort: 8265
                name: dashboard
              - containerPort: 10001
                name: client
            resources:
              requests: {cpu: "4", memory: 16Gi}   # control plane, driver, result writing
              limits: {cpu: "4", memory: 16Gi}
            volumeMounts:
              - name: results
                mountPath: /mnt/results
        volumes:
          - name: results
            persistentVolumeClaim:
              claimName: mapper-pbt-results
  workerGroupSpecs:
    - groupName: cpu
      replicas: 0
      minReplicas: 0
      maxReplicas: 12              # 12 x 16 CPUs = 192 CPUs
      rayStartParams: {}
      template:
        spec:
          containers:
            - name: ray-worker
              image: registry.example.com/mapper-pbt:0.1.0-ray2.60.0
              env:
                - name: OMP_NUM_THREADS
                  value: "1"
              lifecycle:
                # `ray stop` ends every Ray process in this container, which holds only this Ray node.
                preStop:
                  exec:
                    command: ["/bin/sh", "-c", "ray stop"]
              resources:
                requests: {cpu: "16", memory: 32Gi}   # 16 member or rollout-worker processes, 2 GiB each
                limits: {cpu: "16", memory: 32Gi}
              volumeMounts:
                - name: results
                  mountPath: /mnt/results
          volumes:
            - name: results
              persistentVolumeClaim:
                claimName: mapper-pbt-results
