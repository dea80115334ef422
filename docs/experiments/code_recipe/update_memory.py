"""Peak memory of one Monte-Carlo update of a crowd's episodes, in one pass and in chunks (a2c.update_chunk).

    python docs/experiments/code_recipe/update_memory.py CHUNK RECIPE   # CHUNK: none or samples; RECIPE: stable, paper

A batch of 36 agent columns x 300 steps (10,800 samples: a member's 9 slots of 4 crowd worlds of
jobs/code_crowd.yaml, episodes of 300 steps), random observations, fp32; the process's peak resident memory before
and after the update (one setting per process), the update's time, its policy loss and gradient norm (equal across
chunkings up to rounding).
"""

import resource
import sys
import time

import numpy as np
import torch

from mapper_pbt.config import A2CConfig, ModelConfig
from mapper_pbt.learning.learner import A2CLearner, RolloutBatch

torch.set_num_threads(1)
chunk = None if sys.argv[1] == "none" else int(sys.argv[1])
recipe = sys.argv[2]
T, B = 300, 36
rng = np.random.default_rng(0)
batch = RolloutBatch(images=rng.standard_normal((T, B, 3, 15, 15)).astype(np.float32),
                     vectors=rng.standard_normal((T, B, 3)).astype(np.float32), actions=rng.integers(0, 9, (T, B)),
                     rewards=rng.standard_normal((T, B)).astype(np.float32), dones=np.zeros((T, B), bool),
                     active=np.ones((T, B), bool), bootstrap_images=np.zeros((B, 3, 15, 15), np.float32),
                     bootstrap_vectors=np.zeros((B, 3), np.float32), bootstrap_active=np.zeros(B, bool))
learner = A2CLearner(ModelConfig(), A2CConfig(returns="monte_carlo", update_chunk=chunk, bf16=False, recipe=recipe),
                     (3, 15, 15))
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
start = time.perf_counter()
stats = learner.update(batch)
elapsed = time.perf_counter() - start
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(f"update_chunk={sys.argv[1]:>5} recipe {recipe}: {T * B} samples, peak RSS {before / 1024:.0f} MB before the "
      f"update, {after / 1024:.0f} MB after; update {elapsed:.2f} s; policy_loss {stats['policy_loss']:.6f} "
      f"grad_norm {stats['grad_norm']:.6f}")
