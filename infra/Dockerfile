# syntax=docker/dockerfile:1
# The mapper-pbt image: Ray's CPU image (Python 3.11) + CPU-only torch + this project.
# Ray's tested version is pinned once, in constraints.txt (ray==2.60.0; pyproject.toml states a range); the
# base tag below and every image tag and rayVersion in infra/ must say the same version
# (tests/system/test_infra.py checks it).
#
# Build from the repository root (the tag is <project version>-ray<ray version>):
#   docker build -f infra/Dockerfile -t registry.example.com/mapper-pbt:0.1.0-ray2.60.0 .
FROM rayproject/ray:2.60.0-py311-cpu

# One BLAS/OpenMP thread per process: every member and rollout worker is its own process with its own
# CPU reservation, and oversubscribed BLAS threads only slow them all down.
ENV OMP_NUM_THREADS=1 \
    MKL_NUM_THREADS=1 \
    PYTHONUNBUFFERED=1

# The base image's own non-root user (uid 1000), named here so the image never runs as root.
USER ray
# Made by that user (WORKDIR alone may create it owned by root, and pip builds in it).
RUN mkdir -p /home/ray/mapper-pbt
WORKDIR /home/ray/mapper-pbt

# Layer 1, dependencies only (rebuilt when constraints.txt or pyproject.toml change, not when code does).
# torch first, from the CPU index, at the tested version: then the constrained install finds torch==2.13.0
# satisfied (2.13.0+cpu) and never pulls the CUDA build from PyPI.
COPY --chown=ray:users constraints.txt pyproject.toml ./
RUN pip install --no-cache-dir "torch==2.13.0" --index-url https://download.pytorch.org/whl/cpu \
 && python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" \
      > /tmp/requirements.txt \
 && pip install --no-cache-dir -c constraints.txt -r /tmp/requirements.txt \
 && rm /tmp/requirements.txt

# Layer 2, the code: the project itself, its dependencies already there.
COPY --chown=ray:users README.md ./
COPY --chown=ray:users mapper_pbt/ mapper_pbt/
COPY --chown=ray:users jobs/ jobs/
RUN pip install --no-cache-dir --no-deps -c constraints.txt . \
 && python -c "import ray, torch, mapper_pbt; assert torch.version.cuda is None, 'CUDA torch'; \
print('ray', ray.__version__, 'torch', torch.__version__, 'mapper-pbt', mapper_pbt.__version__)"

# Layer 3: compile the numba kernels now (world step, planners, observations, LRA*), into numba's on-disk
# cache beside the installed package, so no member compiles them at start. numba keys its cache by CPU: a
# node with another CPU model than the build machine compiles once more at its first use.
RUN python -m mapper_pbt.cli check jobs/smoke.yaml > /dev/null \
 && python -c "from mapper_pbt.config import load_config; from mapper_pbt.population.train import warm_kernels; \
from mapper_pbt.evaluation import suite; warm_kernels(load_config('jobs/smoke.yaml')); suite.warm_kernels()"
