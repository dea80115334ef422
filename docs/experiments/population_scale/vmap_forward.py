"""Could a host of k members (population.members_per_actor) run its members' forwards as one batched call?

k members' networks (the default ActorCritic, each its own seeded weights) on k batches of agents: a loop
of k forwards against one ``torch.func.vmap`` of ``functional_call`` over the weights stacked by
``torch.func.stack_module_state``, under ``torch.no_grad``, torch on one thread, NCHW and channels_last,
alternated three times (the best of each kept). Prints the machine and its load, then one line per setting::

    python docs/experiments/population_scale/vmap_forward.py
"""

from __future__ import annotations

import copy
import os
import time

import torch
from torch.func import functional_call, stack_module_state, vmap

from mapper_pbt.config import load_config
from mapper_pbt.learning.model import ActorCritic

torch.set_num_threads(1)
CONFIG = load_config(None, [])
SHAPE = CONFIG.env.observation.image_shape


def network(seed: int) -> ActorCritic:
    torch.manual_seed(seed)
    return ActorCritic(CONFIG.model, SHAPE, 3, 9).eval()


def bench(k: int, batch: int, reps: int, channels_last: bool) -> tuple[dict[str, float], float]:
    """The best seconds per call of the loop and of vmap, and their largest difference in an output."""
    models = [network(seed) for seed in range(k)]
    images = [torch.randn(batch, *SHAPE) for _ in range(k)]
    if channels_last:
        models = [m.to(memory_format=torch.channels_last) for m in models]
        images = [i.contiguous(memory_format=torch.channels_last) for i in images]
    vectors = [torch.randn(batch, 3) for _ in range(k)]
    params, buffers = stack_module_state(models)
    base = copy.deepcopy(models[0]).to("meta")

    def forward(p, b, x, v):
        return functional_call(base, (p, b), (x, v))

    stacked_images, stacked_vectors = torch.stack(images), torch.stack(vectors)
    with torch.no_grad():
        loop = [m(i, v) for m, i, v in zip(models, images, vectors, strict=True)]
        batched = vmap(forward)(params, buffers, stacked_images, stacked_vectors)
        difference = max(float((batched[0][j] - loop[j][0]).abs().max()) for j in range(k))
        best: dict[str, float] = {}
        for name in ("loop", "vmap") * 3:
            start = time.perf_counter()
            for _ in range(reps):
                if name == "loop":
                    [m(i, v) for m, i, v in zip(models, images, vectors, strict=True)]
                else:
                    vmap(forward)(params, buffers, stacked_images, stacked_vectors)
            best[name] = min(best.get(name, float("inf")), (time.perf_counter() - start) / reps)
    return best, difference


def main() -> None:
    with open("/proc/cpuinfo") as handle:
        model = next((line.split(":", 1)[1].strip() for line in handle if line.startswith("model name")), "?")
    print(f"cpu {model}, {os.cpu_count()} CPUs, load {os.getloadavg()}")
    for k, batch in [(2, 8), (4, 8), (8, 8), (4, 16), (4, 80)]:
        for channels_last in (False, True):
            best, difference = bench(k, batch, 30, channels_last)
            print(f"k={k} batch/member={batch} channels_last={channels_last}: loop {best['loop'] * 1e3:.2f} ms, "
                  f"vmap {best['vmap'] * 1e3:.2f} ms, speed of vmap {best['loop'] / best['vmap']:.2f} x the loop, "
                  f"max difference {difference:.1e}", flush=True)


if __name__ == "__main__":
    main()
