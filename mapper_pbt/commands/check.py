"""``mapper-pbt check CFG [--set ...]``: a config checked before anything starts (:mod:`mapper_pbt.world.preflight`:
every field, every stage's map and task placement), each stage's effective configuration printed."""

from __future__ import annotations

from typing import Any

from ..config import load_config
from ..world.preflight import check_config, describe


def main(args: Any) -> int:
    """Exit 0 and print each stage's configuration, or one error line."""
    config = load_config(args.config, args.overrides)
    check_config(config)
    print(describe(config), end="")
    print(f"ok: {args.config}: {len(config.curriculum)} stage(s) checked (config, maps, task placement)")
    return 0
