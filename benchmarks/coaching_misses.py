"""Why coached eval episodes missed their goal: every episode of the eval folders under a coaching benchmark's --out
(or of the `oneshot eval` folders given), sorted into what ended it, and the hit rate by how much of what the scoop
carried the pour had to deliver.

An episode of a policy whose pour is metered to a goal G (`oneshot` provenance `goal_kg`) is, in this order:
- within: |transferred - G| <= 5 g and at most 10 g spilled (`report.within_goal`, the eval's own rule);
- spilled: more than 10 g outside every container;
- carried less: the F/T weighed less than G - 5 g in the scoop before the pour (the fill, not the pour, missed);
- overshot: more than G + 5 g delivered (the size of the last flick's send is printed: a cluster);
- out of time: the metered pour's METER_TIMEOUT ended it short;
- short: it stopped short otherwise (e.g. the scoop ran empty of what it could pour).
The share poured is G over what the F/T weighed before the pour: a pour that must deliver most of the payload
flicks a thin layer, whose balls lie back from the lip and leave in clusters (README, Coaching).

Reads only eval_info.json files (no simulation). Run:
    .venv/bin/python benchmarks/coaching_misses.py out/bench_coaching [more folders ...]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from oneshot_lerobot.constants import SUCCESS_MAX_SPILL_KG  # noqa: E402
from oneshot_lerobot.evaluation.report import within_goal  # noqa: E402
from oneshot_lerobot.learning.bandit import GOAL_TOLERANCE_KG  # noqa: E402

G_PER_KG = 1000.0
SHARE_BINS = ((0.0, 0.5), (0.5, 0.8), (0.8, 1.05))  # goal / F/T payload before the pour
CAUSES = ("within", "spilled", "carried less", "overshot", "out of time", "short")


def pour_of(episode: dict) -> dict:
    return next((s for s in episode.get("skills", []) if s.get("skill") == "unscoop"), {})


def cause(episode: dict, goal_kg: float) -> str:
    transferred, spilled = episode["transferred_g"] / G_PER_KG, episode["spilled_g"] / G_PER_KG
    if within_goal(transferred, spilled, goal_kg):
        return "within"
    if spilled > SUCCESS_MAX_SPILL_KG:
        return "spilled"
    carried = (episode.get("ft_estimate_g") or {}).get("carried_g")
    if carried is not None and carried / G_PER_KG < goal_kg - GOAL_TOLERANCE_KG:
        return "carried less"
    if transferred > goal_kg + GOAL_TOLERANCE_KG:
        return "overshot"
    return "out of time" if "time up" in pour_of(episode).get("reason", "") else "short"


def eval_files(paths: list[Path]) -> list[Path]:
    found = []
    for p in paths:
        found += [p] if p.name == "eval_info.json" else sorted(p.rglob("eval_info.json"))
    return found


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="+", type=Path, help="benchmark --out folders, eval folders or eval_info.json files")
    args = ap.parse_args()
    rows = []
    for f in eval_files(args.paths):
        info = json.loads(f.read_text())
        goal = (info.get("oneshot") or {}).get("goal_kg")
        if not goal:
            continue  # an open pour: no goal to miss
        for e in info["per_episode"]:
            carried = (e.get("ft_estimate_g") or {}).get("carried_g")
            flicks = pour_of(e).get("flicks") or []
            rows.append({"eval": f.parent, "goal_g": goal * G_PER_KG, "cause": cause(e, goal),
                         "share": goal * G_PER_KG / carried if carried else None,
                         "last_flick_g": flicks[-1]["sent_kg"] * G_PER_KG if flicks else None,
                         "transferred_g": e["transferred_g"]})
    if not rows:
        print("no eval of a metered policy found under " + ", ".join(map(str, args.paths)), file=sys.stderr)
        return 2
    for goal in sorted({r["goal_g"] for r in rows}):
        mine = [r for r in rows if r["goal_g"] == goal]
        counts = Counter(r["cause"] for r in mine)
        print(f"goal {goal:g} g, {len(mine)} episodes in {len({r['eval'] for r in mine})} eval(s): "
              + ", ".join(f"{c} {counts[c]}" for c in CAUSES if counts[c]))
        over = [r for r in mine if r["cause"] == "overshot" and r["last_flick_g"] is not None]
        if over:
            print("  overshot: delivered " + ", ".join(f"{r['transferred_g']:.1f}" for r in over)
                  + " g; the last flick sent " + ", ".join(f"{r['last_flick_g']:.0f}" for r in over) + " g")
    print("within +-5 g by the share of the F/T payload the pour had to deliver (goal / payload before the pour):")
    for lo, hi in SHARE_BINS:
        mine = [r for r in rows if r["share"] is not None and lo <= r["share"] < hi]
        if mine:
            hits = sum(r["cause"] == "within" for r in mine)
            print(f"  {lo:.2f}-{hi:.2f}: {100 * hits / len(mine):.0f}% ({hits}/{len(mine)})")
    below = [r for r in rows if r["share"] is not None and r["share"] >= SHARE_BINS[-1][1]]
    if below:
        print(f"  payload below the goal: {len(below)} episode(s), none can meet it")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
