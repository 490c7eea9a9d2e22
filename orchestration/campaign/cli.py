"""The campaign command line: ``run``, ``report`` and ``compare``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from orchestration.campaign.definition import CampaignError, load_campaign
from orchestration.campaign.scheduler import execute
from orchestration.campaign.store import Store
from orchestration.process import Interrupted, stop_on_signals

EXIT_OK, EXIT_USAGE = 0, 2


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``campaign.py`` (run, report, compare)."""
    parser = argparse.ArgumentParser(
        prog="campaign.py",
        description="Brute-force fault-tolerance campaign: every combination of faults under "
                    "component variability, simulated in batches on the physics core.",
        epilog="exit status: 0 done, 2 bad arguments or campaign file, 130 interrupted "
               "(run again to resume)",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run or resume a campaign")
    run.add_argument("definition", type=Path, help="campaign TOML file, e.g. campaigns/paper.toml")
    run.add_argument("--out", type=Path, default=None,
                     help="results folder (default results/campaign-<name>-<controller>[-no-"
                          "isolation]); resumes if present")
    run.add_argument("--chunk-size", type=_positive, default=2000,
                     help="scenarios per batch (default 2000)")
    run.add_argument("--scheduler", default="none",
                     help="none (this process, default), local (Dask local cluster) or a "
                          "Dask scheduler address tcp://HOST:PORT")
    run.add_argument("--workers", type=_positive, default=2, help="local cluster workers")
    run.add_argument("--draws", type=_non_negative, default=None,
                     help="override the variability draws of every row (0: nominal only)")
    run.add_argument("--seed", type=_non_negative, default=None,
                     help="override the campaign seed (a whole number >= 0)")
    run.add_argument("--rows", default=None, help="comma-separated row names to run")
    run.add_argument("--controller", default=None, choices=("robust", "paper"),
                     help="controller (default: the file's, else robust)")
    run.add_argument("--no-isolation", dest="isolation", action="store_const", const=False,
                     default=None, help="plant without the per-zone isolation contactors "
                                        "(the paper's hardware)")
    run.add_argument("--no-progress", action="store_true")
    run.add_argument("--no-report", action="store_true", help="skip the figure and tables")
    rep = sub.add_parser("report", help="PDF figure and Table 1 from a results folder")
    rep.add_argument("folder", type=Path)
    cmp_ = sub.add_parser("compare", help="Table 1 and Figure 8 of several results folders "
                                          "side by side")
    cmp_.add_argument("folders", type=Path, nargs="+")
    cmp_.add_argument("--out", type=Path, default=Path("docs/campaign"),
                      help="where compare.md and figure8_compare.png go (default docs/campaign)")
    return parser


def _positive(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 1")
    return int(text)


def _non_negative(text: str) -> int:
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 0")
    return int(text)


def main(argv=None) -> int:
    """Parse and run a command; returns the exit status. SIGINT and SIGTERM stop it
    within a second (130, 143), keeping every chunk stored so far."""
    parser = build_parser()
    args = parser.parse_args(argv)
    with stop_on_signals():
        return _command(parser, args)


def _command(parser, args) -> int:
    from orchestration.campaign import report as campaign_report

    try:
        if args.command == "compare":
            for folder in args.folders:
                if not (folder / "campaign.sqlite").is_file():
                    raise CampaignError(f"{folder} has no campaign.sqlite")
            for path in campaign_report.compare(args.folders, args.out):
                print(path)
            return EXIT_OK
        if args.command == "report":
            if not (args.folder / "campaign.sqlite").is_file():
                raise CampaignError(f"{args.folder} has no campaign.sqlite")
            store = Store(args.folder / "campaign.sqlite")
            try:
                if store.meta("definition") is None:
                    raise CampaignError(f"{args.folder}/campaign.sqlite holds no campaign yet "
                                        "(a run stopped before its first chunk)")
            finally:
                store.close()
            for path in campaign_report.report(args.folder):
                print(path)
            return EXIT_OK
        if args.scheduler not in ("none", "local") and not args.scheduler.startswith("tcp://"):
            raise CampaignError(f"--scheduler {args.scheduler!r}: use none, local or "
                                "tcp://HOST:PORT")
        rows = args.rows.split(",") if args.rows else None
        campaign = load_campaign(args.definition, draws=args.draws, seed=args.seed, rows=rows,
                                 controller=args.controller, isolation=args.isolation)
        out = args.out or Path("results") / f"campaign-{campaign.name}-{campaign.controller}" \
            f"{'' if campaign.isolation else '-no-isolation'}"
        t0 = time.perf_counter()
        execute(campaign, out, chunk_size=args.chunk_size, scheduler=args.scheduler,
                workers=args.workers, progress=not args.no_progress)
        elapsed = time.perf_counter() - t0
        print(f"done in {elapsed:.1f} s: {out / 'campaign.sqlite'}")
        if not args.no_report:
            for path in campaign_report.report(out):
                print(path)
    except CampaignError as err:
        parser.print_usage(sys.stderr)
        print(f"campaign.py: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except Interrupted as stop:
        print(f"campaign.py: interrupted by {stop.name}; the chunks stored so far are kept, "
              "run the same command again to resume", file=sys.stderr)
        return stop.status
    return EXIT_OK


def console_main() -> None:
    """Entry point of ``turbineshell-campaign``: :func:`main`, then leave at once
    (:func:`orchestration.cosim.fmi.exit_now`): an interrupted chunk's thread is not waited for."""
    from orchestration.process import exit_now

    exit_now(main())
