"""The coordinator's one line per generation (``train``'s progress): stage, best and mean success, mean
return, agent-steps/s, what was replaced, the time left, members left out and reward-hacking alerts."""

from __future__ import annotations

import time

from ..config import Config
from .seam import GenerationSummary


def progress_line(config: Config, summary: GenerationSummary, generation_now: int, stage_index: int,
                  stage_generations: int, time_left: float | None) -> str:
    """One line per generation: stage, best and mean success, mean return, agent-steps/s, the time left
    (``left``; ``eta`` is the evolution rate only)."""
    generation = summary.generation
    if summary.already_done:
        return f"gen {generation:4d} | done: {summary.done_reason}"
    if summary.stopped:
        return f"gen {generation:4d} | stopped before selection; resume point: last complete generation"
    if not summary.reported:
        return f"gen {generation:4d} | no member reported: {dict(summary.failures)}"
    stage = config.curriculum[summary.stage_index]
    stage_total = f"/{stage.generations}" if stage.generations else ""
    done_in_stage = stage_generations if stage_index == summary.stage_index else stage_total[1:]
    rate = summary.agent_steps / summary.wall_s if summary.wall_s > 0 else float("nan")
    left_text = "?" if time_left is None else time.strftime("%H:%M:%S", time.gmtime(time_left))
    line = (f"gen {generation:4d} | stage {stage.name} {done_in_stage}{stage_total} | success best "
            f"{summary.best_success:.2f} mean {summary.mean_success:.2f} | return "
            f"{summary.mean_return:8.2f} | {rate:8.0f} agent-steps/s | {summary.wall_s:6.1f} s "
            f"| replaced {sorted(summary.replaced)} | left {left_text}")
    if summary.failures:
        line += f" | left out {sorted(summary.failures)}"
    for alert in summary.alerts:
        line += f" | ALERT {alert.message}"
    return line
