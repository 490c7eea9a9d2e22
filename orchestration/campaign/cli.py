"""The campaign command line: ``run``, ``report`` and ``compare``.

Exit status:

- 0: done (``report``, ``compare``: every row of every store complete);
- 2: bad arguments or campaign file (a limit of :mod:`.definition` exceeded included),
  a damaged store, an output folder that cannot be created or written, a
  ``--scheduler`` address that is malformed or where no Dask scheduler answers within
  :data:`~.scheduler.SCHEDULER_TIMEOUT_S`; one line, before any work;
- 5: a report (``report``, ``compare``, or ``run``'s own) written from an incomplete
  store: the rows it lacks scenarios of are marked partial in the tables and figure,
  and named in a one-line warning;
- 130, 143: interrupted by SIGINT (Ctrl-C) or SIGTERM; the chunks stored so far are
  kept and the same command resumes.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from orchestration.campaign.definition import MAX_CHUNK_SIZE, CampaignError, load_campaign
from orchestration.campaign.scheduler import SCHEDULER_TIMEOUT_S, check_scheduler, execute
from orchestration.campaign.store import Store, check_folder
from orchestration.process import Interrupted, stop_on_signals

#: Exit statuses (see the module docstring): done, usage error, report of an incomplete
#: store (130 and 143, interrupted, come from :class:`orchestration.process.Interrupted`).
EXIT_OK, EXIT_USAGE, EXIT_INCOMPLETE = 0, 2, 5

EPILOG = ("exit status: 0 done; 2 bad arguments, campaign file or limit, damaged store, "
          "output folder that cannot be created, unreachable or malformed --scheduler "
          "address (one line, before any work); 5 report written from an incomplete store "
          "(its partial rows are marked and named in a warning); 130 / 143 interrupted by "
          "SIGINT / SIGTERM (run the same command again to resume)")

REPORT_EPILOG = ("exit status: 0 every row of every store complete; 5 written from an incomplete "
                 "store (its partial rows are marked in the tables and figure and named in a "
                 "one-line warning); 2 no usable store, or a folder that cannot be written")


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``campaign.py`` (run, report, compare)."""
    parser = argparse.ArgumentParser(
        prog="campaign.py",
        description="Brute-force fault-tolerance campaign: every combination of faults under "
                    "component variability, simulated in batches on the physics core.",
        epilog=EPILOG,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run or resume a campaign", epilog=EPILOG)
    run.add_argument("definition", type=Path, help="campaign TOML file, e.g. campaigns/paper.toml")
    run.add_argument("--out", type=Path, default=None,
                     help="results folder (default results/campaign-<name>-<controller>[-no-"
                          "isolation][-end-cell-thermocouples][-duplex]); resumes if present")
    run.add_argument("--chunk-size", type=_chunk_size, default=2000,
                     help=f"scenarios per batch (default 2000, at most {MAX_CHUNK_SIZE})")
    run.add_argument("--scheduler", default="none",
                     help="none (this process, default), local (Dask local cluster) or a "
                          "Dask scheduler address tcp://HOST:PORT (it must answer within "
                          f"{SCHEDULER_TIMEOUT_S:g} s)")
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
    run.add_argument("--end-cell-thermocouples", action="store_const", const=True,
                     default=None, help="fit a thermocouple on each of the four end cells "
                                        "(the hardware option; default: the file's key "
                                        "end_cell_thermocouples, else none)")
    run.add_argument("--duplex-thermocouples", action="store_const", const=True,
                     default=None, help="fit a duplex thermocouple (two elements) in each "
                                        "zone (the hardware option; default: the file's key "
                                        "duplex_thermocouples, else one element)")
    run.add_argument("--noise", type=_kelvin, default=None, metavar="K",
                     help="thermocouple noise, standard deviation in K on every zone and "
                          "blanket reading (default: the file's noise_K, else 0)")
    run.add_argument("--resolution", type=_kelvin, default=None, metavar="K",
                     help="transmitter quantisation step in K (default: the file's "
                          "resolution_K, else 0)")
    run.add_argument("--no-progress", action="store_true")
    run.add_argument("--no-report", action="store_true", help="skip the figure and tables")
    rep = sub.add_parser("report", help="PDF figure and Table 1 from a results folder",
                         epilog=REPORT_EPILOG)
    rep.add_argument("folder", type=Path)
    cmp_ = sub.add_parser("compare", help="Table 1 and Figure 8 of several results folders "
                                          "side by side", epilog=REPORT_EPILOG)
    cmp_.add_argument("folders", type=Path, nargs="+")
    cmp_.add_argument("--out", type=Path, default=Path("docs/campaign"),
                      help="where compare.md and figure8_compare.png go (default docs/campaign)")
    return parser


def _positive(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 1")
    return int(text)


def _chunk_size(text: str) -> int:
    size = _positive(text)
    if size > MAX_CHUNK_SIZE:
        raise argparse.ArgumentTypeError(f"{text} is over the limit of {MAX_CHUNK_SIZE} "
                                         "scenarios per chunk (MAX_CHUNK_SIZE)")
    return size


def _kelvin(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of kelvin >= 0")
    return value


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
                _check_store(folder)
            check_folder(args.out)
            return _reported(campaign_report.compare(args.folders, args.out))
        if args.command == "report":
            _check_store(args.folder)
            return _reported(campaign_report.report(args.folder))
        check_scheduler(args.scheduler)
        rows = args.rows.split(",") if args.rows else None
        campaign = load_campaign(args.definition, draws=args.draws, seed=args.seed, rows=rows,
                                 controller=args.controller, isolation=args.isolation,
                                 end_cell_thermocouples=args.end_cell_thermocouples,
                                 duplex_thermocouples=args.duplex_thermocouples,
                                 noise_K=args.noise, resolution_K=args.resolution)
        noisy = campaign.noise_K or campaign.resolution_K
        out = args.out or Path("results") / f"campaign-{campaign.name}-{campaign.controller}" \
            f"{'' if campaign.isolation else '-no-isolation'}" \
            f"{'-end-cell-thermocouples' if campaign.end_cell_thermocouples else ''}" \
            f"{'-duplex' if campaign.duplex_thermocouples else ''}" \
            f"{f'-noise-{campaign.noise_K:g}K-{campaign.resolution_K:g}K' if noisy else ''}"
        check_folder(out)
        t0 = time.perf_counter()
        execute(campaign, out, chunk_size=args.chunk_size, scheduler=args.scheduler,
                workers=args.workers, progress=not args.no_progress)
        elapsed = time.perf_counter() - t0
        print(f"done in {elapsed:.1f} s: {out / 'campaign.sqlite'}")
        if not args.no_report:
            return _reported(campaign_report.report(out))
    except CampaignError as err:
        parser.print_usage(sys.stderr)
        print(f"campaign.py: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except Interrupted as stop:
        print(f"campaign.py: interrupted by {stop.name}; the chunks stored so far are kept, "
              "run the same command again to resume", file=sys.stderr)
        return stop.status
    return EXIT_OK


def _check_store(folder: Path) -> None:
    """Refuse a folder without a usable, bound campaign.sqlite (one line)."""
    if not (folder / "campaign.sqlite").is_file():
        raise CampaignError(f"{folder} has no campaign.sqlite")
    store = Store(folder / "campaign.sqlite")
    try:
        if store.meta("definition") is None:
            raise CampaignError(f"{folder}/campaign.sqlite holds no campaign yet "
                                "(a run stopped before its first chunk)")
    finally:
        store.close()


def _reported(result) -> int:
    """Print a report's files; warn in one line of the incomplete rows (exit 5)."""
    for path in result.paths:
        print(path)
    if result.complete:
        return EXIT_OK
    from orchestration.campaign.report import describe

    print(f"campaign.py: warning: incomplete store, the report covers the stored scenarios "
          f"only ({describe(result.incomplete)} scenarios stored); run the campaign again to "
          f"complete it (exit {EXIT_INCOMPLETE})", file=sys.stderr)
    return EXIT_INCOMPLETE


def console_main() -> None:
    """Entry point of ``turbineshell-campaign``: :func:`main`, then leave at once
    (:func:`orchestration.cosim.fmi.exit_now`): an interrupted chunk's thread is not waited for."""
    from orchestration.process import exit_now

    exit_now(main())
