"""The network alone, fp32 against bf16 autocast: one Adam step of a batch (default 256) and inference of a
small batch (default 16), samples/s, alternated in one process (docs/experiments/speed/README.md).

    OMP_NUM_THREADS=1 .venv/bin/python docs/experiments/speed/bench_network.py [--batch 256] [--infer-batch 16]
                                                                          [--rounds 3]
"""

from __future__ import annotations

import argparse
import time

import torch

from mapper_pbt.config import ModelConfig
from mapper_pbt.learning.learner import bf16_supported
from mapper_pbt.learning.model import ActorCritic


def measure(bf16: bool, batch: int, infer_batch: int, seconds: float = 3.0) -> tuple[float, float]:
    model = ActorCritic(ModelConfig()).to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(model.parameters())
    generator = torch.Generator().manual_seed(0)
    images = torch.rand(batch, 3, 15, 15, generator=generator).to(memory_format=torch.channels_last)
    vectors = torch.rand(batch, 3, generator=generator)

    def step() -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            logits, values = model(images, vectors)
        loss = logits.float().logsumexp(1).mean() + values.float().pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    def infer() -> None:
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            model(images[:infer_batch], vectors[:infer_batch])

    rates = []
    for fn, size in ((step, batch), (infer, infer_batch)):
        for _ in range(3):
            fn()
        count, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            fn()
            count += 1
        rates.append(size * count / (time.perf_counter() - start))
    return rates[0], rates[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--infer-batch", type=int, default=16)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"native bf16: {bf16_supported()}; torch {torch.__version__}, 1 thread")
    for round_ in range(1, args.rounds + 1):
        for bf16 in (False, True):
            train, infer = measure(bf16, args.batch, args.infer_batch)
            print(f"round {round_} {'bf16' if bf16 else 'fp32'}: training {train:,.0f} samples/s (batch "
                  f"{args.batch}), inference {infer:,.0f} samples/s (batch {args.infer_batch})")


if __name__ == "__main__":
    main()
