"""k members' forwards: a loop of k forwards vs one torch.func.vmap over stacked weights (1 thread)."""
import copy, sys, time
import numpy as np, torch
from torch.func import stack_module_state, functional_call, vmap
from mapper_pbt.config import load_config
from mapper_pbt.learning.model import ActorCritic
torch.set_num_threads(1)
cfg = load_config(None, [])
shape = cfg.env.observation.image_shape
def make(seed):
    torch.manual_seed(seed)
    return ActorCritic(cfg.model, shape, 3, 9).eval()
def bench(k, batch, reps, channels_last):
    models = [make(s) for s in range(k)]
    if channels_last:
        models = [m.to(memory_format=torch.channels_last) for m in models]
    imgs = [torch.randn(batch, *shape) for _ in range(k)]
    if channels_last:
        imgs = [i.contiguous(memory_format=torch.channels_last) for i in imgs]
    vecs = [torch.randn(batch, 3) for _ in range(k)]
    params, buffers = stack_module_state(models)
    base = copy.deepcopy(models[0]).to("meta")
    def f(p, b, x, v):
        return functional_call(base, (p, b), (x, v))
    X, V = torch.stack(imgs), torch.stack(vecs)
    with torch.no_grad():
        ref = [m(i, v) for m, i, v in zip(models, imgs, vecs)]
        out = vmap(f)(params, buffers, X, V)
        err = max(float((out[0][j] - ref[j][0]).abs().max()) for j in range(k))
        best = {}
        for name in ("loop", "vmap", "loop", "vmap", "loop", "vmap"):
            t = time.perf_counter()
            for _ in range(reps):
                if name == "loop":
                    [m(i, v) for m, i, v in zip(models, imgs, vecs)]
                else:
                    vmap(f)(params, buffers, X, V)
            dt = (time.perf_counter() - t) / reps
            best[name] = min(best.get(name, 1e9), dt)
    return best, err
print("cpu", open("/proc/cpuinfo").read().split("model name")[1].split("\n")[0], "load", __import__("os").getloadavg())
for k, batch in [(2, 8), (4, 8), (8, 8), (4, 16), (4, 80)]:
    for cl in (False, True):
        best, err = bench(k, batch, 30, cl)
        print(f"k={k} batch/member={batch} channels_last={cl}: loop {best['loop']*1e3:.2f} ms, vmap {best['vmap']*1e3:.2f} ms, ratio loop/vmap {best['loop']/best['vmap']:.2f}, max diff {err:.1e}", flush=True)
