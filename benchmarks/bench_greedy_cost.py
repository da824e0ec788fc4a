"""Does the imitation cost itself lead to the goal? The one-step greedy policy per world.

    python benchmarks/bench_greedy_cost.py --out OUT [--starts 100] [--nodes 40,80,160]
        [--scenarios paper,drift,embodiment,swirl,obstacle]

``OUT`` is a finished reproduction (``dbnoil reproduce --out OUT``). For each world (its
seed-0 expert, its configuration, OIL's tuned cost scale from ``OUT/tuning/chosen.json``) the
one-step greedy policy of :func:`dbnoil.experiments.rhat_gap.greedy_policy_costs` takes, at
every step, the action of least imitation cost (eq. (7), and eqs. (4) and (6) alone) and
learns nothing; its outcomes from the seed-0 test starts say whether the expert's cost leads
to the goal at all. Where it does not, no learner rewarded by that cost can be expected to.
With ``--nodes``, the ``obstacle`` world's expert is also refitted from the same
demonstrations with each vocabulary size (``gng.max_nodes``), the greedy policy rerun on it.
Prints markdown tables.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dbnoil import fit_expert
from dbnoil.experiments.rhat_gap import greedy_policy_costs
from dbnoil.experiments.runs import load_run_context, load_run_demonstrations, starts_for
from dbnoil.world.scenarios import demonstration_seed

COLUMNS = ("global", "action", "state")


def _outcomes(expert, cfg, starts, column: str) -> str:
    _, out = greedy_policy_costs(expert, cfg, starts, policy=column)
    names, counts = np.unique(out, return_counts=True)
    got = dict(zip(names.tolist(), counts.tolist(), strict=True))
    return " / ".join(str(got.get(k, 0)) for k in ("success", "collision", "outside", "lost"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--starts", type=int, default=100)
    ap.add_argument("--scenarios", default="paper,swirl,drift,embodiment,obstacle")
    ap.add_argument("--nodes", default="", help="vocabulary sizes to refit obstacle's expert at")
    args = ap.parse_args()
    out = Path(args.out)
    chosen = json.loads((out / "tuning" / "chosen.json").read_text())
    print(
        f"One-step greedy policy on the imitation cost, {args.starts} test starts of seed 0; "
        "each cell: success / collision / outside / lost"
    )
    print()
    print("| world | clusters | OIL's cost scale | R_hat (eq. 7) | P_dot (eq. 4) | P_ddot (eq. 6) |")
    print("|---|---|---|---|---|---|")
    for sc in args.scenarios.split(","):
        ctx = load_run_context(out, sc, 0)
        scale = chosen.get(sc, {}).get("OIL", {}).get("cost_scale")
        cfg = ctx.config.with_updates(learner={"cost_scale": scale}) if scale else ctx.config
        starts = starts_for(0, cfg, n=args.starts)
        cells = [_outcomes(ctx.expert, cfg, starts, c) for c in COLUMNS]
        m = ctx.expert.params.means.shape[0]
        print(f"| `{sc}` | {m} | {cfg.learner.cost_scale:g} | " + " | ".join(cells) + " |")
    if args.nodes:
        ctx = load_run_context(out, "obstacle", 0)
        demos = load_run_demonstrations(out, "obstacle", 0)
        scale = chosen.get("obstacle", {}).get("OIL", {}).get("cost_scale")
        print()
        print("`obstacle`, the expert refitted from the same demonstrations:")
        print()
        print("| gng.max_nodes | clusters | R_hat greedy: success / collision / outside / lost |")
        print("|---|---|---|")
        for nodes in (int(n) for n in args.nodes.split(",")):
            cfg = ctx.config.with_updates(
                gng={"max_nodes": nodes}, **({"learner": {"cost_scale": scale}} if scale else {})
            )
            expert = fit_expert(demos, cfg, seed=demonstration_seed("obstacle", cfg, 0))
            starts = starts_for(0, cfg, n=args.starts)
            m = expert.params.means.shape[0]
            print(f"| {nodes} | {m} | {_outcomes(expert, cfg, starts, 'global')} |")


if __name__ == "__main__":
    main()
