# Ray cluster launcher config (AWS example): `ray up infra/cluster.yaml`. See infra/README.md.
# Sized for jobs/cluster.yaml: 64 members x (1 member CPU + 2 rollout-worker CPUs) = 192 CPUs
# = 12 workers of 16 vCPUs; the head runs only Ray's control plane and the driver.
# Token authentication is on: RAY_AUTH_MODE=token on every node, and the token file you generated
# with `ray get-auth-token --generate` is copied to every node (file_mounts).

cluster_name: mapper-pbt

max_workers: 12                 # 12 x 16 vCPUs = 192 CPUs, the population of 64 with 2 rollout workers each
upscaling_speed: 1.0
idle_timeout_minutes: 10        # give idle workers back 10 minutes after a run ends

docker:
  # The project image (infra/Dockerfile), tag <project version>-ray<ray version>; push it first.
  image: registry.example.com/mapper-pbt:0.1.0-ray2.60.0
  container_name: mapper-pbt
  pull_before_run: true
  run_options:
    - --ulimit nofile=65536:65536
    - -e RAY_AUTH_MODE=token    # every Ray process in the container enforces and presents the token
    - -e OMP_NUM_THREADS=1
    - -v /mnt/results:/mnt/results   # the shared results volume (EFS, mounted on the host below)

provider:
  type: aws
  region: us-west-2
  availability_zone: us-west-2a,us-west-2b
  cache_stopped_nodes: false    # terminate, do not stop, workers the autoscaler removes

auth:
  ssh_user: ubuntu              # the default AMI (an Ubuntu deep-learning AMI with docker)

available_node_types:
  ray.head.default:
    resources: {"CPU": 0}       # no members on the head: it keeps GCS, the dashboard and the driver responsive
    node_config:
      InstanceType: m5.2xlarge  # 8 vCPUs, 32 GiB: control plane, driver, checkpoint and result writing
      BlockDeviceMappings:
        - DeviceName: /dev/sda1
          Ebs:
            VolumeSize: 200     # GiB: docker image, Ray logs and the object-store spill directory
  ray.worker.cpu:
    min_workers: 0              # scale from zero; the autoscaler adds workers when the members ask for CPUs
    max_workers: 12
    resources: {}               # detected: 16 CPUs each
    node_config:
      InstanceType: c5.4xlarge  # 16 vCPUs, 32 GiB: compute-bound members and rollout workers
      BlockDeviceMappings:
        - DeviceName: /dev/sda1
          Ebs:
            VolumeSize: 100     # GiB: docker image and Ray logs
      # Spot instances are cheaper but a reclaimed node kills its members (Ray restarts them, up to
      # population.max_restarts). Uncomment to use them:
      # InstanceMarketOptions:
      #   MarketType: spot

head_node_type: ray.head.default

file_mounts:
  # The cluster token: generate it once locally with `ray get-auth-token --generate` (it lands in
  # ~/.ray/auth_token, Ray's default token path, where the nodes look for it too).
  "~/.ray/auth_token": "~/.ray/auth_token"

# Run on each host before docker starts: mount the shared EFS file system for results at /mnt/results.
# Replace fs-XXXXXXXX with your file system's id (and open NFS, port 2049, in the nodes' security group).
initialization_commands:
  - sudo mkdir -p /mnt/results
  - >-
    mountpoint -q /mnt/results ||
    sudo mount -t nfs4 -o nfsvers=4.1,rsize=1048576,wsize=1048576,hard,timeo=600,retrans=2
    fs-XXXXXXXX.efs.us-west-2.amazonaws.com:/ /mnt/results
  - sudo chmod 777 /mnt/results

# Run inside the container on every node: everything is in the image already, so only check it.
setup_commands:
  - python -c "import ray, torch, mapper_pbt; print('ray', ray.__version__, 'torch', torch.__version__)"

head_setup_commands:
  - pip install --no-cache-dir 'boto3>=1.4.8'   # the autoscaler on the head launches EC2 instances

worker_setup_commands: []

head_start_ray_commands:
  # `ray stop` ends every Ray process on the machine: right here, on a node the autoscaler dedicates to this
  # cluster; never on a shared machine (stop a head you started there by its process id).
  - ray stop
  - >-
    ulimit -n 65536;
    RAY_AUTH_MODE=token ray start --head --port=6379 --object-manager-port=8076
    --autoscaling-config=~/ray_bootstrap_config.yaml --dashboard-host=127.0.0.1

worker_start_ray_commands:
  - ray stop
  - >-
    ulimit -n 65536;
    RAY_AUTH_MODE=token ray start --address=$RAY_HEAD_IP:6379 --object-manager-port=8076
