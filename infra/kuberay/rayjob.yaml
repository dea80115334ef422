# A KubeRay RayJob: creates a Ray cluster, runs `mapper-pbt train jobs/cluster.yaml` on it, and deletes
# the cluster when the run ends. Token authentication as in raycluster.yaml (KubeRay v1.6 or newer):
#   kubectl create secret generic mapper-pbt-ray-token --from-file=auth_token=$HOME/.ray/auth_token
#   kubectl apply -f infra/kuberay/rayjob.yaml
#   kubectl get rayjob mapper-pbt-cluster -o jsonpath='{.status.jobId}'   # = the run id
# Results: /mnt/results/<run_id>/ on the mapper-pbt-results volume (it outlives the cluster).
---
# The same ReadWriteMany claim as raycluster.yaml (applying it twice changes nothing).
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
kind: RayJob
metadata:
  name: mapper-pbt-cluster
  labels:
    app.kubernetes.io/name: mapper-pbt
spec:
  # K8sJobMode: a submitter pod runs `ray job submit`. KubeRay defines RAY_JOB_SUBMISSION_ID in that pod,
  # and Kubernetes expands $(RAY_JOB_SUBMISSION_ID) in its command, so the run id is the submission id
  # (KubeRay's status.jobId). The path jobs/cluster.yaml is relative to the working_dir below.
  submissionMode: K8sJobMode
  entrypoint: mapper-pbt train jobs/cluster.yaml --run-id $(RAY_JOB_SUBMISSION_ID) --output /mnt/results
  # The submitter pod (KubeRay's default: the head's image) uploads the image's copy of the project as
  # the job's working directory, as `ray job submit --working-dir .` does from a checkout.
  runtimeEnvYAML: |
    working_dir: /home/ray/mapper-pbt
  shutdownAfterJobFinishes: true   # delete the Ray cluster once the run ends; the results volume stays
  ttlSecondsAfterFinished: 600     # ... 10 minutes later, time to read the final logs
  backoffLimit: 0                  # a failed run is resumed by hand (`--resume RUN_ID`), not resubmitted blindly
  rayClusterSpec:
    rayVersion: "2.60.0"           # must equal the Ray in the image (pinned in pyproject.toml)
    authOptions:
      mode: token
      secretName: mapper-pbt-ray-token
    headGroupSpec:
      rayStartParams:
        num-cpus: "0"              # no members on the head: it keeps GCS, the dashboard and the driver responsive
        dashboard-host: "0.0.0.0"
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
        replicas: 12               # 12 x 16 CPUs = 192 CPUs, all at once: the population starts together
        minReplicas: 12
        maxReplicas: 12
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
