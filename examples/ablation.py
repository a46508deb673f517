"""The API behind ``safetime ablate``: a small grid of fallbacks under dropout.

    python examples/ablation.py [--seeds 3] [--steps 150] [--out out/ablation_example]
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from safetime_env.ablation import check_claims, format_table, make_tasks, run_ablation, summarize, write_outputs


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=150)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", default="out/ablation_example")
    args = parser.parse_args(argv)

    grid: dict[str, list[Any]] = {
        "fallback": ["stop", "hold", "safe_time"],
        "filter": [None],
        "dropout": ["ge_loss0.3_burst1", "ge_loss0.3_burst25"],  # short and long outages
        "policy": ["patrol"],
    }
    tasks = make_tasks(grid, seeds=args.seeds, max_cycles=args.steps)
    records = run_ablation(tasks, workers=args.workers)
    write_outputs(records, args.out)
    rows = summarize(records)
    print(format_table(rows))
    for claim in check_claims(rows):
        print(("holds: " if claim["holds"] else "FAILS: ") + claim["claim"] + " - " + claim["detail"])
    return records


if __name__ == "__main__":
    main()
