"""`python -m jaxrts.tournament CONFIG.json`: run (or resume) a tournament and write its reports.

Options: `--output-dir DIR` (instead of the config's), `--report-only` (analyse the CSV already
there, play nothing), `--no-progress`, `--all-replays` (index.html links a replay of every saved
game, not only the first of each matchup and seat order). The config is validated before anything runs."""

from __future__ import annotations

import argparse
import json
import sys


def main(argv=None) -> int:
    from jaxrts.tournament.config import ConfigError, load_config
    from jaxrts.tournament.report import write_reports
    from jaxrts.tournament.runner import Tournament

    ap = argparse.ArgumentParser(prog="python -m jaxrts.tournament", description=__doc__)
    ap.add_argument("config", help="tournament JSON config")
    ap.add_argument("--output-dir", default=None)
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--all-replays", action="store_true",
                    help="a replay page for every saved game (default: one per matchup and "
                         "seat order)")
    args = ap.parse_args(argv)
    try:
        cfg = load_config(args.config, output_dir=args.output_dir)
        t = Tournament(cfg)
    except (ConfigError, ValueError) as e:
        print(f"invalid tournament config {args.config}: {e}", file=sys.stderr)
        return 2
    records = t.records() if args.report_only else t.run(progress=not args.no_progress)
    files = write_reports(cfg, records, t.out, all_replays=args.all_replays)
    print(json.dumps({"games": len(records), "output_dir": str(t.out), **files}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
