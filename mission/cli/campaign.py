"""`humaq campaign`: gradual-learning campaigns and the paper-style report.

    humaq campaign --mission indoor --sets 5 --trials 20 --method humaq,fresh --out DIR
    humaq campaign --all --trials 20 --out DIR          # six environments × every method
    humaq campaign --report-only --out DIR              # rebuild DIR/report.md from DIR

Every run's record lands under DIR/<mission>/<method>/trial-NNN/set-X/, the per-run results
in DIR/<mission>/<method>/results.jsonl, and the report (tables, CSVs, plots) is rebuilt from
everything under DIR after each campaign. --json's object: `mission.report.summary_json`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from companion.humaq.config import preset_names
from mission.campaign import (
    CampaignError,
    CampaignPlan,
    load_campaign_results,
    load_settings,
    run_campaign,
)

PRESET_HELP = (
    "HuMAQ preset of every core-based method that names none of its own (humaq_paper names "
    "'paper'); the same as preset = NAME in the settings' [core]"
)
JSON_HELP = (
    "last stdout line: one JSON object {confidence, reference, report, missions: "
    "{MISSION: {methods: {METHOD: {trials, sets, set_names, update_limit, updates_mean, "
    "updates_ci95, updates_median, censored_runs, time_mean_s, time_ci95_s, success_rate, "
    "success_ci, reached, runs, contacts_mean, last_over_first}}}}, paired: [{mission, "
    "reference, method, set, n_pairs, diff_mean, diff_ci_low, diff_ci_high, wilcoxon_p, "
    "note, pairs_dropped}]}; per-set lists run A, B, C...; updates count unreached runs "
    "at the update limit; NaN is null"
)


def _parser(defaults: dict[str, Any]) -> argparse.ArgumentParser:
    c = defaults["campaign"]
    p = argparse.ArgumentParser(
        prog="humaq campaign",
        description="Sets A-E (tables carried over) x N seeded trials x methods, with the "
        "paper's tables and plots in DIR/report.md.",
    )
    p.add_argument("--mission", help="embedded mission name(s) or file(s), comma-separated")
    every = "the paper's six environments (campaign.all_missions); --method defaults to all"
    p.add_argument("--all", action="store_true", help=every)
    p.add_argument("--method", help="method(s), comma-separated, or 'all' (default humaq; "
                   "all with --all)")  # fmt: skip
    p.add_argument("--sets", type=int, default=c["sets"], help=f"default {c['sets']}")
    p.add_argument("--trials", type=int, default=c["trials"], help=f"default {c['trials']}")
    p.add_argument("--seed", type=int, default=c["seed"], help=f"campaign seed ({c['seed']})")
    p.add_argument("--out", type=Path, required=True, help="campaign directory DIR")
    p.add_argument("--workers", type=int, default=c["workers"], help="local worker processes")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start local)")
    p.add_argument("--config", type=Path, help="TOML overriding mission/defaults.toml")
    p.add_argument("--preset", choices=preset_names(), help=PRESET_HELP)
    for flag, text in (
        ("--report-only", "rebuild the report from DIR"),
        ("--resume", "keep trials DIR already finished with the same settings; run the rest"),
        ("--no-plots", "skip the PNG figures"),
        ("--json", JSON_HELP),
        ("--quiet", "no progress bar"),
    ):
        p.add_argument(flag, action="store_true", help=text)
    return p


def _split(value: str, every: list[str]) -> tuple[str, ...]:
    if value.strip() == "all":
        return tuple(every)
    return tuple(v.strip() for v in value.split(",") if v.strip())


def _plan(args: argparse.Namespace, settings: dict[str, Any]) -> CampaignPlan:
    c = settings["campaign"]
    if args.all:
        missions = tuple(c["all_missions"])
        if args.mission:
            raise CampaignError("--all and --mission: give one or the other")
    elif args.mission:
        missions = _split(args.mission, list(c["all_missions"]))
    else:
        raise CampaignError("--mission NAME (or --all) is required unless --report-only")
    method_arg = args.method or ("all" if args.all else "humaq")
    methods = _split(method_arg, list(c["all_methods"]))
    if not methods:
        raise CampaignError(
            f"--method: expected a method name, a comma list or 'all', got {method_arg!r}"
        )
    if args.preset is not None:
        settings = {**settings, "core": {**settings.get("core", {}), "preset": args.preset}}
    same = ("sets", "trials", "seed", "workers", "backend", "address", "resume")
    return CampaignPlan(missions=missions, methods=methods, out_dir=args.out, settings=settings,
                        **{k: getattr(args, k) for k in same})  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Entry point of `humaq campaign`; 0 on success, 2 for bad input."""
    try:
        return _main(list(sys.argv[1:] if argv is None else argv))
    except CampaignError as exc:
        print(f"humaq campaign: {exc}", file=sys.stderr)
        return 2


def _main(argv: list[str]) -> int:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--config", type=Path, default=None)
    settings = load_settings(pre.parse_known_args(argv)[0].config)
    args = _parser(settings).parse_args(argv)
    # matplotlib loads only once the arguments are good
    from mission.report import build_report, method_order, summary_json

    t0 = time.perf_counter()
    if args.report_only:
        results = load_campaign_results(args.out)
        order = method_order(settings)
        pairs = sorted({(r.mission, r.method) for r in results},
                       key=lambda p: (p[0], order.get(p[1], len(order)), p[1]))  # fmt: skip
    else:
        plan = _plan(args, settings)
        results = run_campaign(plan, progress=not args.quiet)
        pairs = [(m, k) for m in {r.mission: 0 for r in results} for k in plan.methods]
        results = load_campaign_results(args.out)  # the report covers all of DIR
    report = build_report(args.out, results, settings, plots=not args.no_plots)
    summary = summary_json(results, settings, pairs, report)
    for mission, entry in summary["missions"].items():
        for method, s in entry["methods"].items():
            print(
                f"{mission}/{method}: {s['trials']} trials, updates per set "
                + ", ".join("–" if u is None else f"{u:.1f}" for u in s["updates_mean"])
                + f"; reached at last set {s['reached'][-1]}/{s['runs'][-1]}"
            )
    print(f"report: {report} ({time.perf_counter() - t0:.1f} s)")
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
