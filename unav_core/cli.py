"""The ``unav`` command: ``unav data {list,fetch,build}``, ``unav reproduce``, ``unav estimate``, ``unav train``,
``unav evaluate``, ``unav check``, ``unav readme``.

Each subcommand is a ``cmd_<name>`` function that calls the library and prints; it imports the library
inside (lazy), so ``unav --help`` starts without torch or SUMO; ``train`` and ``evaluate`` live in
:mod:`unav_core.cli_train`."""

from __future__ import annotations

import argparse
import sys
from contextlib import nullcontext

from .cli_train import add_subcommands as add_train_subcommands
from .config import PROFILES
from .maps.cities import CITIES, get_city
from .processes import stop_on_signals


def cmd_data_list(_args) -> int:
    from .maps.sources import DataError, find_source

    for city in CITIES:
        try:
            src = find_source(city)
            where = f"{src.kind}: {src.path}"
        except DataError as exc:
            where = str(exc)
        print(f"{city.key:8s} {city.name:17s} {where}")
    return 0


def cmd_data_fetch(args) -> int:
    from .maps.sources import NoDataError, fetch_city

    try:
        path = fetch_city(get_city(args.city), timeout_s=args.timeout)
    except NoDataError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"saved {path}")
    return 0


def cmd_data_build(args) -> int:
    from .maps.dataset import load_study_graphs, network_stats

    for item in load_study_graphs(args.cities or None, radius_m=args.radius):
        if item.graph is None:
            print(f"{item.city.key:8s} no data: {item.reason}")
            continue
        s = network_stats(item.graph)
        hit = "cache hit" if item.report.cache_hit else "built"
        print(f"{item.city.key:8s} {s['nodes']} nodes, {s['edges']} edges, {s['road_length_km']} km "
              f"({hit}, {item.report.seconds:.2f} s)")
    return 0


def cmd_reproduce(args) -> int:
    from .reproduce import NotebookError, ReproductionInterruptedError, reproduce

    try:
        reproduce(args.profile, out_dir=args.out_dir, only=args.only, force=args.force,
                  executor=args.executor, address=args.address, estimate=args.estimate)
    except NotebookError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except ReproductionInterruptedError as exc:
        print(f"interrupted: {exc}", file=sys.stderr)
        return 130
    return 0


def cmd_estimate(args) -> int:
    from .study.experiments.profile_estimate import estimate_profile

    methods = {} if args.budget_methods is None else {"budget_methods": args.budget_methods}
    print(estimate_profile(args.profile, workers=args.workers, probe_episodes=args.probe_episodes,
                           **methods).summary())
    return 0


def cmd_check(args) -> int:
    from .report.check import main_check

    return main_check(args.rest)


def cmd_readme(args) -> int:
    from .report.readme import DEFAULT_README, DEFAULT_TABLES_DIR, update_readme

    readme = args.readme or DEFAULT_README
    changed = update_readme(readme, args.tables or DEFAULT_TABLES_DIR, check=args.check)
    if args.check:
        print(f"{readme}: results block {'out of date; run `unav readme`' if changed else 'up to date'}")
        return int(changed)
    print(f"{readme}: results block {'rewritten' if changed else 'already up to date'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``unav`` command."""
    p = argparse.ArgumentParser(prog="unav", description="IraqiUNav reproduction artifact")
    sub = p.add_subparsers(dest="command", required=True)
    data = sub.add_parser("data", help="road data: list, fetch, build").add_subparsers(dest="action", required=True)
    data.add_parser("list", help="where each city's roads come from").set_defaults(fn=cmd_data_list)
    f = data.add_parser("fetch", help="download a city's roads with osmnx")
    f.add_argument("city")
    f.add_argument("--timeout", type=float, default=30.0, help="seconds per request")
    f.set_defaults(fn=cmd_data_fetch)
    b = data.add_parser("build", help="compile (or load cached) study graphs and print their size")
    b.add_argument("cities", nargs="*")
    b.add_argument("--radius", type=float, default=None, help="study radius override (m)")
    b.set_defaults(fn=cmd_data_build)
    r = sub.add_parser("reproduce", help="run every notebook with papermill")
    r.add_argument("--profile", default="quick", choices=sorted(PROFILES))
    r.add_argument("--out-dir", default=None, help="where paper_tables/ and figures/ go (default: repo)")
    r.add_argument("--only", nargs="*", default=None, help="notebook name prefixes, e.g. 01 05")
    r.add_argument("--force", action="store_true", help="re-run notebooks whose inputs are unchanged")
    r.add_argument("--executor", default="local", choices=("local", "ray"),
                   help="where the experiment grid runs: local process pool (default) or Ray")
    r.add_argument("--address", default=None,
                   help="Ray cluster to join with --executor ray ('auto': the one `ray start` runs here; "
                        "default: a private Ray on this machine)")
    r.add_argument("--no-estimate", dest="estimate", action="store_false",
                   help="skip the training estimate printed before the first notebook (short probe runs)")
    r.set_defaults(fn=cmd_reproduce)
    add_train_subcommands(sub)
    e = sub.add_parser("estimate", help="measured estimate of a profile's training time (short probe runs)")
    e.add_argument("--profile", default="quick", choices=sorted(PROFILES))
    e.add_argument("--probe-episodes", type=int, default=300, help="episodes of each method's probe run")
    e.add_argument("--workers", type=int, default=None, help="runs trained at once (default: the profile's)")
    e.add_argument("--budget-methods", nargs="*", default=None,
                   help="methods of notebook 13's budget runs (it picks the proposed method and the two "
                        "strongest baselines of Table 6; default: the pick of the committed runs.csv of the profile)")
    e.set_defaults(fn=cmd_estimate)

    c = sub.add_parser("check", help="compare generated tables with the paper's", add_help=False)
    c.add_argument("rest", nargs=argparse.REMAINDER)
    c.set_defaults(fn=cmd_check)
    rd = sub.add_parser("readme", help="rewrite README.md's results block from paper_tables/")
    rd.add_argument("--readme", default=None, help="README file (default: the repository's README.md)")
    rd.add_argument("--tables", default=None, help="generated tables folder (default: the repository's paper_tables)")
    rd.add_argument("--check", action="store_true", help="exit 1 if the block is out of date; write nothing")
    rd.set_defaults(fn=cmd_readme)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``unav`` command."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["check"]:  # argparse.REMAINDER does not pass leading --options through
        return cmd_check(argparse.Namespace(rest=argv[1:]))
    args = build_parser().parse_args(argv)
    line = (f"stopped: `unav {_command_name(args)}` was interrupted (SIGINT or SIGTERM). "
            f"{_RESUME.get(args.command, '')}".rstrip())
    try:  # reproduce guards itself and says which notebook it stopped in
        with nullcontext() if args.fn is cmd_reproduce else stop_on_signals(line):
            return int(args.fn(args) or 0)
    except (ValueError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1


_RESUME = {
    "data": "Finished cities stay cached (written atomically); run the same command again to build the rest.",
    "train": "Run the same command again to resume from the run's last checkpoint.",
    "evaluate": "Nothing was written; run the same command again.",
    "estimate": "Nothing was written; run the same command again (world caches already built are kept).",
    "readme": "Run the same command again (the README is written atomically).",
}
"""What a stopped command kept and how to go on, per top-level command (``check`` and ``reproduce``
guard themselves)."""


def _command_name(args: argparse.Namespace) -> str:
    return " ".join(filter(None, (args.command, getattr(args, "action", None))))


if __name__ == "__main__":
    sys.exit(main())
