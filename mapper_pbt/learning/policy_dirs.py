"""Shipped policies on disk, the one owner of their names: which names are the paper's methods
(:data:`SHIPPED`), where ``policies/`` is, which directories are policies, what a name or path resolves to
(:func:`find`) and a policy's manifest (:func:`read_manifest`).

:mod:`mapper_pbt.learning.policy_io` reads a policy directory as a checkpoint and
:mod:`mapper_pbt.learning.policies` exports and loads them (module doc there: the layout); both import this
module, which imports neither.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

from ..errors import MapperError


class PolicyError(MapperError, ValueError):
    """A policy spec names no usable checkpoint, or the checkpoint cannot run the requested setting."""


#: The paper's methods, by their shipped names: what each is and the presets that train it.
SHIPPED: dict[str, str] = {
    "mapper": "MAPPER: jobs/stage1.yaml, then jobs/stage2.yaml --init-from the stage-1 run",
    "mapper-no-traj": "MAPPER w/o traj: jobs/ablation_no_traj.yaml, then jobs/ablation_no_traj_stage2.yaml",
    "mapper-no-guid": "MAPPER w/o guid: jobs/ablation_no_guid.yaml, then jobs/ablation_no_guid_stage2.yaml",
    "primal-star": "PRIMAL*: jobs/primal_star.yaml, then jobs/primal_star_stage2.yaml",
    "mapper-general": "MAPPER for new layouts (beyond the paper): jobs/general.yaml --init-from mapper with "
                      "carrot guidance and masked blocked moves (docs/experiments/general/README.md)",
    "mapper-code": "MAPPER trained as the authors' code trains it, with the blocked-move mask (beyond the paper): "
                   "jobs/code_stage1.yaml, then jobs/code_stage2.yaml --init-from it, both with "
                   "model.mask_blocked_moves=true (docs/experiments/code_recipe/README.md)",
    "mapper-doors": "MAPPER-code fine-tuned on rooms, mazes and aisles (beyond the paper): jobs/code_doors.yaml "
                    "--init-from mapper-code with env.guidance.carrot_lookahead=1, trained the way it acts "
                    "(docs/experiments/code_recipe/README.md)",
    "mapper-crowd": "MAPPER-doors fine-tuned in crowds with the occupied-cell mask (beyond the paper): "
                    "jobs/code_crowd.yaml --init-from mapper-doors with model.mask_occupied_moves=true, trained the "
                    "way it acts (docs/experiments/code_recipe/README.md)",
}
#: The paper's column of each shipped name (``mapper-pbt report`` labels other policies by their config).
METHODS = {"mapper": "MAPPER", "mapper-no-traj": "MAPPER w/o traj", "mapper-no-guid": "MAPPER w/o guid",
           "primal-star": "PRIMAL*", "mapper-general": "MAPPER-general", "mapper-code": "MAPPER-code",
           "mapper-doors": "MAPPER-doors", "mapper-crowd": "MAPPER-crowd"}
WEIGHTS_FILE = "weights.pt"
MANIFEST_FILE = "manifest.json"
MANIFEST_VERSION = 1
NAME = re.compile(r"[a-z0-9][a-z0-9_.-]*")


def policies_root() -> Path:
    """The directory of shipped policies (module doc): ``$MAPPER_PBT_POLICIES`` or the checkout's
    ``policies/``."""
    return Path(os.environ.get("MAPPER_PBT_POLICIES") or Path(__file__).resolve().parents[2] / "policies")


def is_policy_dir(path: str | os.PathLike[str]) -> bool:
    path = Path(path)
    return (path / WEIGHTS_FILE).is_file() and (path / MANIFEST_FILE).is_file()


def available(root: str | os.PathLike[str] | None = None) -> dict[str, Path]:
    """The policies present under ``root`` (default :func:`policies_root`), by name."""
    root = Path(root) if root is not None else policies_root()
    if not root.is_dir():
        return {}
    return {p.name: p for p in sorted(root.iterdir()) if p.is_dir() and NAME.fullmatch(p.name) and is_policy_dir(p)}


def known_names(root: str | os.PathLike[str] | None = None) -> list[str]:
    """The shipped names and every other policy present, in that order."""
    return list(SHIPPED) + [n for n in available(root) if n not in SHIPPED]


def is_name(text: str) -> bool:
    """Whether ``text`` is a policy name (shipped or present) rather than a path."""
    return isinstance(text, str) and text in known_names()


def find(spec: str | os.PathLike[str]) -> Path | None:
    """The policy directory ``spec`` names: an existing policy directory, the ``weights.pt`` inside one, or
    a policy name; None when ``spec`` is some other existing path (a run directory, a member checkpoint).
    :class:`PolicyError` for a name that is not a path and not a policy present here. An object-store URI is
    never a policy directory here (None: a run or checkpoint there, read by ``policy_io``)."""
    from ..results.storage import is_uri

    if is_uri(spec):
        return None
    path = Path(spec)
    if path.exists():
        if path.is_dir() and is_policy_dir(path):
            return path
        if path.is_file() and path.name == WEIGHTS_FILE and is_policy_dir(path.parent):
            return path.parent
        return None
    name = str(spec)
    present = available()
    if name in present:
        return present[name]
    root = policies_root()
    if name in SHIPPED:
        raise PolicyError(f"policy {name!r}: not exported yet ({str(root / name)!r} holds no {WEIGHTS_FILE} and "
                          f"{MANIFEST_FILE}); train it ({SHIPPED[name]}), then `mapper-pbt policy export RUN_DIR "
                          f"--name {name}`, or set MAPPER_PBT_POLICIES to a policies directory")
    raise PolicyError(f"policy {name!r}: unknown; expected one of {', '.join(known_names())} (in {str(root)!r}), "
                      "a run directory or a member checkpoint file")


def read_manifest(directory: str | os.PathLike[str]) -> dict[str, Any]:
    path = Path(directory) / MANIFEST_FILE
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise PolicyError(f"policy manifest {str(path)!r}: unreadable ({error})") from None
    if not isinstance(manifest, dict) or "config" not in manifest:
        raise PolicyError(f"policy manifest {str(path)!r}: expected a JSON object with 'config'")
    return manifest
