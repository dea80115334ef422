"""The explore arm's hyperparameters and alerts as compact rows (docs/experiments/code_recipe/README.md):

    python docs/experiments/code_recipe/explore.py /work/runs/code

Every ``code-mask-explore-s<seed>`` run under the directory: each member's hyperparameters per generation (as it
trained with them, the ``selection`` table's ``hp_*`` columns) into ``explore_hyperparameters.parquet``, and its
reward-hacking alerts into ``explore_alerts.parquet``, both beside this file; a run compacted again replaces its
own rows, the rows of runs not under the directory are kept.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from mapper_pbt import results

OUT = Path(__file__).resolve().parent
HYPERPARAMETERS = OUT / "explore_hyperparameters.parquet"
ALERTS = OUT / "explore_alerts.parquet"


def _merged(frame: pd.DataFrame, path: Path) -> pd.DataFrame:
    if not path.exists():
        return frame
    kept = pd.read_parquet(path)
    return pd.concat([kept[~kept.run.isin(set(frame.run))], frame], ignore_index=True)


def compact(runs_dir: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    hyper, alerts = [], []
    for run_dir in sorted(runs_dir.glob("code-mask-explore-s*")):
        selection = results.read(run_dir, "selection")
        columns = ["generation", "member_id", "replaced", "source_member_id", "fitness",
                   *[c for c in selection.columns if c.startswith("hp_")], "explore"]
        hyper.append(selection[columns].assign(run=run_dir.name))
        alerts.append(results.read(run_dir, "alerts")[["generation", "member_id", "kind", "window", "return_change",
                                                       "success_change"]].assign(run=run_dir.name))
    hyper_frame = _merged(pd.concat(hyper, ignore_index=True), HYPERPARAMETERS)
    alert_frame = _merged(pd.concat(alerts, ignore_index=True), ALERTS)
    hyper_frame.to_parquet(HYPERPARAMETERS, index=False)
    alert_frame.to_parquet(ALERTS, index=False)
    return hyper_frame, alert_frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs_dir", type=Path)
    hyper, alerts = compact(parser.parse_args().runs_dir)
    print(f"{len(hyper)} hyperparameter rows, {len(alerts)} alerts -> {OUT}")


if __name__ == "__main__":
    main()
