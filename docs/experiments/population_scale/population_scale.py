"""Bytes moved per shared generation against the population size N (docs/experiments/population_scale/README.md):
the measured points of ``mapper-pbt bench population --json`` outputs, and a projection (a count, not a
measurement) from the schedule itself (``population/slots.py``: ``routes``) to 512 members, against the
all-to-all exchange every host would need if every world held every member.

    .venv/bin/python docs/experiments/population_scale/population_scale.py OUT.png BENCH_OUTPUT [BENCH_OUTPUT ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from mapper_pbt.population.slots import routes  # noqa: E402


def measured(paths: list[str]) -> list[dict]:
    points = []
    for path in paths:
        last = [line for line in Path(path).read_text().splitlines() if line.startswith("{")]
        if last:
            points.extend(json.loads(last[-1])["results"])
    return points


def projected_installs(size: int, agents: int) -> int:
    """Weight installs of one round: every host installs the weights it is handed, less its own."""
    needs, _ = routes(size, agents, 0, 0)
    return sum(len([j for j in handed if j != host]) for host, (handed, _) in needs.items())


def main(out: str, paths: list[str]) -> None:
    points = measured(paths)
    agents = int(points[0]["agents_per_world"]) if points else 4
    # Bytes of one install and of the pieces per member and round, from the measured runs.
    install = next((p["weight_bytes"] / p["weight_installs"] for p in points if p["weight_installs"]), 474_792)
    piece = next((p["piece_bytes"] / p["rounds"] / p["size"] for p in points if p["rounds"]), 0.0)
    rounds = next((p["rounds"] for p in points), 2.0)
    sizes = [4, 8, 16, 32, 64, 128, 256, 512]
    drawn = [rounds * (projected_installs(n, agents) * install + n * piece) / 2**20 for n in sizes]
    all_to_all = [rounds * (n * (n - 1) * install + n * piece * (n - 1) / max(1, agents - 1)) / 2**20
                  for n in sizes]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(sizes, drawn, "o-", label=f"drawn worlds (A = {agents}): projected from the schedule")
    ax.plot(sizes, all_to_all, "s--", color="grey", label="every world holds every member: projected")
    for mode, marker in (("ray", "^"), ("local", "v")):
        chosen = [p for p in points if p["mode"] == mode]
        if chosen:
            ax.plot([p["size"] for p in chosen], [p["bytes_per_generation"] / 2**20 for p in chosen], marker,
                    ms=9, linestyle="none", label=f"measured ({mode})")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("population size N")
    ax.set_ylabel(f"MB moved per generation ({rounds:g} rounds)")
    ax.set_title("shared: weights + rollout pieces per generation")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    for n, d, a in zip(sizes, drawn, all_to_all, strict=True):
        print(f"N {n:4d}: drawn {d:10.1f} MB/gen, all-to-all {a:10.1f} MB/gen (projected)")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
