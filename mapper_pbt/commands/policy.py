"""``mapper-pbt policy``: ``policy export RUN_DIR --name NAME`` (a run's best member of its latest complete
generation into ``policies/<name>/``) and ``policy list`` (the shipped policies, whether each is present, and the
training their lineage recorded). The policies themselves are :mod:`mapper_pbt.learning.policies`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..learning.policies import SHIPPED, available, export, lineage, policies_root, read_manifest


def main(args: Any) -> int:
    """``mapper-pbt policy export RUN_DIR --name NAME`` and ``mapper-pbt policy list [--root] [--json]``."""
    if args.policy_command == "export":
        target = export(args.run_dir, args.name, root=args.to, overwrite=args.force)
        manifest = read_manifest(target)
        size = sum(p.stat().st_size for p in target.iterdir())
        print(f"exported policy {args.name!r} to {target} ({size / 1e6:.2f} MB): run "
              f"{manifest['source']['run_id']}, generation {manifest['generation']}, member {manifest['member_id']}, "
              f"{manifest['member_agent_steps']:,} agent-steps of that member")
        return 0
    root = Path(args.root) if getattr(args, "root", None) else policies_root()
    present = available(root)
    rows = []
    for name in list(SHIPPED) + [n for n in present if n not in SHIPPED]:
        if name in present:
            manifest = read_manifest(present[name])
            rows.append({"name": name, "present": True, "method": manifest.get("method"),
                         "generation": manifest.get("generation"), "agent_steps": manifest.get("agent_steps"),
                         "run_id": (manifest.get("source") or {}).get("run_id"), "path": str(present[name]),
                         "lineage": lineage(manifest)})
        else:
            rows.append({"name": name, "present": False, "how": SHIPPED[name]})
    if args.json:
        print(json.dumps({"root": str(root), "policies": rows}))
        return 0
    print(f"policies in {root}:")
    for row in rows:
        if row["present"]:
            timed = [link["wall_time_s"] for link in row["lineage"] if link["wall_time_s"] is not None]
            print(f"  {row['name']:16s} {row['method'] or ''} run {row['run_id']}, generation {row['generation']}, "
                  f"{sum(timed) / 60:.0f} min of training recorded by {len(timed)} of its {len(row['lineage'])} runs")
        else:
            print(f"  {row['name']:16s} not exported yet: {row['how']}")
    return 0
