"""``mapper-pbt maps``: ``maps list`` (the bundled maps) and ``maps generate KIND`` (a generated map as a
MovingAI ``.map`` file, or its parameters with ``--list-params``). It sits above :mod:`mapper_pbt.world.maps`
and :mod:`mapper_pbt.world.generators`, which do not import it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import MapError
from ..map_specs import KINDS, PARAMETERS, parse_value
from ..results.files import atomic_write
from ..world.generators import generate, write_movingai
from ..world.maps import bundled_names, load_map


def _parse_param(text: str) -> tuple[str, Any]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise MapError(f"--param {text!r}: expected NAME=VALUE or NAME=LOW,HIGH")
    try:
        return name.strip(), parse_value(value)
    except ValueError:
        raise MapError(f"--param {text!r}: value {value!r} is not a number or a LOW,HIGH (LOW..HIGH) pair") from None


def main(args: Any) -> int:
    """``mapper-pbt maps [list]`` and ``mapper-pbt maps generate KIND ...``."""
    command = getattr(args, "maps_command", None) or "list"
    if command == "list":
        for name in bundled_names():
            m = load_map(name)
            print(f"{name:12s} {m.height:4d} x {m.width:<4d} obstacles {100 * m.obstacles.mean():5.1f}%")
        return 0
    if args.kind not in PARAMETERS:
        raise MapError(f"maps generate: kind {args.kind!r}: expected one of {', '.join(KINDS)}")
    if args.list_params:
        for name, rule in PARAMETERS[args.kind].items():
            print(f"{name:14s} default {rule.default!s:14s} {rule.doc}")
        return 0
    params = dict(_parse_param(text) for text in args.params)
    grid = generate(args.kind, args.seed, params, num_agents=args.agents, num_dynamic=args.dynamic)
    text = write_movingai(grid)
    if args.output is None:
        print(text, end="")
        return 0
    out = Path(args.output)
    if out.suffix != ".map":
        raise MapError(f"--output {args.output!r}: expected a file name ending in .map")
    atomic_write(out, lambda f: f.write(text.encode()))
    print(f"wrote {out} ({grid.name}: {grid.height} x {grid.width}, obstacles {100 * grid.obstacles.mean():.1f}%)")
    return 0
