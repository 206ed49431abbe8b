"""Run a tournament from a JSON config and write its reports (the study of thesis chapter 6).

    python experiments/tournament.py experiments/configs/tournament_bots.json
    python experiments/tournament.py experiments/configs/tournament_java.json   # vs CoacAI, Mayari
    python experiments/tournament.py CONFIG --report-only      # analyse the CSV already there

The same as `python -m jaxrts.tournament`; an interrupted run resumes from its `results.csv`."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxrts.tournament.__main__ import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
